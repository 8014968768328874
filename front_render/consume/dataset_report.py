"""`front-render report OUT`: one HTML page of plots to judge whether a dataset suits a model.

Numbers are gathered from the published annotation set (and run_report.json for the camera sampler),
per split and overall, then drawn with matplotlib into PNGs beside `OUT/report/index.html`. The page
records the published version it describes; post removes a report of another version, and `preview`
makes it again, so a report never describes an older dataset.
"""

from __future__ import annotations

import html
import io
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import categories, derived, records
from ..core.atomic import write_bytes
from ..core.errors import InputError
from ..core.exrio import read_depth
from ..core.jsonio import read_json
from ..core.lock import OutLock
from ..core.paths import SPLITS, Layout
from . import coco_stream

DEPTH_VIEWS = 48  # per split, evenly spaced: depth histograms read these views' EXRs, not all of them
DEPTH_BINS = np.linspace(0.0, 10.0, 51)
ALL = "all"


@dataclass
class SplitFacts:
    images: int = 0
    houses: set[str] = field(default_factory=set)
    per_class: Counter = field(default_factory=Counter)
    per_image: list[int] = field(default_factory=list)
    occlude_rate: list[float] = field(default_factory=list)
    visible_px: list[int] = field(default_factory=list)
    things: int = 0
    boundary: int = 0
    usable: int = 0
    ignored: int = 0
    models: set[str] = field(default_factory=set)
    exposure: list[float] = field(default_factory=list)
    modes: Counter = field(default_factory=Counter)
    sun_elevation: list[float] = field(default_factory=list)
    depth: np.ndarray = field(default_factory=lambda: np.zeros(len(DEPTH_BINS) - 1))
    layout_depth: np.ndarray = field(default_factory=lambda: np.zeros(len(DEPTH_BINS) - 1))
    depth_views: int = 0

    def add(self, other: SplitFacts) -> None:
        for name in self.__dataclass_fields__:
            mine, theirs = getattr(self, name), getattr(other, name)
            if isinstance(mine, set):
                mine |= theirs
            elif isinstance(mine, Counter):
                mine.update(theirs)
            else:
                setattr(self, name, mine + theirs)


def gather(ds: Layout, depth_views: int = DEPTH_VIEWS) -> dict[str, SplitFacts]:
    """Facts per split and overall (`all`)."""
    facts = {}
    for split in SPLITS:
        facts[split] = _split_facts(ds, split, depth_views)
    total = SplitFacts()
    for f in facts.values():
        total.add(f)
    return {**facts, ALL: total}


def _split_facts(ds: Layout, split: str, depth_views: int) -> SplitFacts:
    """Streamed (coco_stream.py): per image and per thing only the numbers the plots need."""
    path = ds.annotations("amodal", split)
    f = SplitFacts()
    depth_files, ids = [], []
    for im in coco_stream.checked(path, "images", records.ImageEntry):
        f.houses.add(im["house_uid"])
        ids.append(im["id"])
        depth_files.append((im["depth_file"], im["layout_depth_file"]))
        light = im.get("lighting") or {}
        f.modes[light.get("mode", "camera (fixed exposure)")] += 1
        if "exposure" in light:
            f.exposure.append(float(light["exposure"]))
        if "sun_elevation_deg" in light:
            f.sun_elevation.append(float(light["sun_elevation_deg"]))
    per_image: Counter[int] = Counter()
    for a in coco_stream.checked(path, "annotations", records.AmodalAnnotation):
        per_image[a["image_id"]] += 1
        f.per_class[categories.BY_ID[a["category_id"]].name] += 1
        f.occlude_rate.append(a["occlude_rate"])
        f.visible_px.append(round(a["area"] * (1.0 - a["occlude_rate"])))  # amodal area x visible fraction
        f.boundary += bool(a["boundary"])
        f.usable += records.usable_for_shape(a)
        f.ignored += a["iscrowd"]
        f.models.add(a["jid"])
        f.things += 1
    f.images = len(depth_files)
    f.per_image = [per_image.get(i, 0) for i in ids]
    picked = depth_files[:: max(1, -(-len(depth_files) // depth_views))] if depth_views else []
    for files in picked:
        for name, rel in zip(("depth", "layout_depth"), files, strict=True):
            d = read_depth(ds.root / rel)
            getattr(f, name)[:] += np.histogram(d[d > 0], bins=DEPTH_BINS)[0]
    f.depth_views = len(picked)
    return f


def _sampler_rooms(ds: Layout) -> list[dict]:
    """The camera sampler's per-room outcome of the last run (run_report.json), when it sampled."""
    try:
        rep = read_json(ds.run_report)
    except InputError:  # no run report (a copied dataset): the page says so
        return []
    houses = rep.get("per_house", []) if isinstance(rep, dict) else []
    return [r for h in houses if isinstance(h, dict) for r in (h.get("sampler") or {}).get("rooms", [])]


_COLOURS = {"train": "#3b75af", "test": "#ef8636", ALL: "#555555"}


def _legend(ax) -> None:
    if ax.get_legend_handles_labels()[0]:  # an empty split has no line to name
        ax.legend(fontsize=8)


def _hists(ax, facts, attr: str, bins, xlabel: str, log: bool = False) -> None:
    for name, f in facts.items():
        values = getattr(f, attr)
        if len(values):
            ax.hist(values, bins=bins, histtype="step", lw=1.8, color=_COLOURS.get(name), label=f"{name} ({len(values)})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    if log:
        ax.set_xscale("log")
    _legend(ax)


def _plot_classes(fig, facts) -> str:
    ax = fig.add_subplot()
    names = [n for n, _ in facts[ALL].per_class.most_common()][::-1]
    y = np.arange(len(names))
    splits = [s for s in facts if s != ALL]
    for k, s in enumerate(splits):
        ax.barh(y + (k - (len(splits) - 1) / 2) * 0.8 / len(splits), [facts[s].per_class[n] for n in names],
                height=0.8 / len(splits), color=_COLOURS.get(s), label=s)
    ax.set_yticks(y, [n[:38] for n in names], fontsize=7)
    ax.set_xlabel("things (instances)")
    ax.legend(fontsize=8)
    fig.set_figheight(max(3.0, 0.22 * len(names) + 1.2))
    return "Things per class and split (modal instances; one per visible thing)."


def _plot_per_image(fig, facts) -> str:
    top = max((max(f.per_image, default=0) for f in facts.values()), default=0)
    _hists(fig.add_subplot(), facts, "per_image", np.arange(top + 2) - 0.5, "things in the image")
    return "Things per image."


def _plot_occlusion(fig, facts) -> str:
    a, b = fig.subplots(1, 2)
    _hists(a, facts, "occlude_rate", np.linspace(0, 1, 21), "occlusion rate (hidden / amodal area)")
    top = max((max(f.visible_px, default=1) for f in facts.values()), default=1)
    _hists(b, facts, "visible_px", np.geomspace(1, max(top, 2) + 1, 30), "visible pixels per thing", log=True)
    return "Occlusion rate per thing (its visible fraction is 1 minus it) and the visible area per thing."


def _plot_shares(fig, facts) -> str:
    ax = fig.add_subplot()
    rows = (("boundary", "cut by the image border"), ("usable", "usable for shape"), ("ignored", "ignored (iscrowd)"))
    x = np.arange(len(rows))
    for k, (name, f) in enumerate(facts.items()):
        shares = [getattr(f, r) / max(f.things, 1) for r, _ in rows]
        ax.bar(x + (k - (len(facts) - 1) / 2) * 0.8 / len(facts), shares, width=0.8 / len(facts),
               color=_COLOURS.get(name), label=f"{name} ({f.things} things)")
    ax.set_xticks(x, [label for _, label in rows])
    ax.set_ylim(0, 1)
    ax.set_ylabel("share of things")
    ax.legend(fontsize=8)
    return ("Boundary objects, things usable for shape (visible, inside the image, a model valid on their side, "
            "not ignored) and ignored slivers, as shares of all things.")


def _plot_depth(fig, facts) -> str:
    a, b = fig.subplots(1, 2, sharey=True)
    mid = (DEPTH_BINS[1:] + DEPTH_BINS[:-1]) / 2
    for ax, attr, title in ((a, "depth", "depth (modal)"), (b, "layout_depth", "layout depth (walls, floor, ceiling)")):
        for name, f in facts.items():
            h = getattr(f, attr)
            if h.sum():
                ax.plot(mid, h / h.sum(), color=_COLOURS.get(name), lw=1.8, label=f"{name} ({f.depth_views} views)")
        ax.set_xlabel(f"{title}, m")
        _legend(ax)
    a.set_ylabel("share of pixels with a surface")
    return (f"Distributions of depth and layout depth over the pixels with a surface, read from at most "
            f"{DEPTH_VIEWS} evenly spaced views per split.")


def _plot_lighting(fig, facts) -> str:
    a, b = fig.subplots(1, 2)
    if any(f.exposure for f in facts.values()):
        _hists(a, facts, "exposure", np.geomspace(0.05, 20, 30), "exposure multiplier per view", log=True)
    else:
        a.text(0.5, 0.5, "fixed exposure: no per-view record", ha="center", va="center", transform=a.transAxes)
    modes = facts[ALL].modes
    b.bar(list(modes), list(modes.values()), color="#777777")
    b.set_ylabel("views")
    if facts[ALL].sun_elevation:
        b.set_title(f"sun elevation {np.min(facts[ALL].sun_elevation):.0f}°-{np.max(facts[ALL].sun_elevation):.0f}°",
                    fontsize=9)
    return "Exposure per view and the lighting modes of the views."


def _plot_sampler(fig, rooms: list[dict]) -> str:
    a, b = fig.subplots(1, 2)
    if not rooms:
        for ax in (a, b):
            ax.text(0.5, 0.5, "no sampling recorded\n(official cameras, or no run_report.json)", ha="center",
                    va="center", transform=ax.transAxes)
        return "The camera sampler's outcome per room (this run used no sampler)."
    outcome = Counter("no view: " + r["why"] if "why" in r else ("all asked" if r["found"] >= r["asked"] else
                      "fewer than asked") + f" ({r.get('step', '?')})" for r in rooms)
    a.barh(list(outcome), list(outcome.values()), color="#3b75af")
    a.set_xlabel("rooms")
    a.tick_params(axis="y", labelsize=7)
    why: Counter[str] = Counter()
    for r in rooms:
        why.update(r.get("rejected", {}))
    names = [n for n, _ in why.most_common(8)][::-1]
    b.barh([n[:34] for n in names], [why[n] for n in names], color="#ef8636")
    b.set_xlabel("rejected candidates")
    b.tick_params(axis="y", labelsize=7)
    fig.set_figwidth(11)
    return f"The camera sampler per room ({len(rooms)} rooms): what it found, and why candidates were rejected."


def _plot_models(fig, facts) -> str:
    ax = fig.add_subplot()
    splits = [s for s in facts if s != ALL]
    shared = set.intersection(*(facts[s].models for s in splits)) if len(splits) > 1 else set()
    bars = {f"{s} models": len(facts[s].models) for s in splits} | {"in both splits": len(shared)}
    ax.bar(list(bars), list(bars.values()), color=[_COLOURS.get(s, "#c44") for s in splits] + ["#c44"])
    ax.set_ylabel("distinct 3D models (jid)")
    return (f"Distinct 3D models per split; {len(shared)} appear in both (their things are invalid on the train "
            "side, so train and test shapes stay disjoint).")


PLOTS = (("classes", "Things per class", _plot_classes), ("per_image", "Things per image", _plot_per_image),
         ("occlusion", "Occlusion", _plot_occlusion), ("shares", "Boundary, usable, ignored", _plot_shares),
         ("depth", "Depth", _plot_depth), ("lighting", "Lighting and exposure", _plot_lighting),
         ("sampler", "Camera sampler", None), ("models", "Models shared between splits", _plot_models))


def _draw(folder: Path, facts: dict[str, SplitFacts], rooms: list[dict]) -> list[tuple[str, str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    out = []
    for name, title, plot in PLOTS:
        fig = plt.figure(figsize=(9, 3.6), dpi=100)
        caption = _plot_sampler(fig, rooms) if plot is None else plot(fig, facts)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        write_bytes(folder / f"{name}.png", buf.getvalue())
        out.append((name, title, caption))
    return out


def _table(facts: dict[str, SplitFacts]) -> str:
    rows = (("images", lambda f: f.images), ("houses", lambda f: len(f.houses)), ("things", lambda f: f.things),
            ("usable for shape", lambda f: f.usable), ("boundary", lambda f: f.boundary),
            ("distinct models", lambda f: len(f.models)),
            ("mean things per image", lambda f: f"{np.mean(f.per_image):.2f}" if f.per_image else "-"),
            ("mean occlusion rate", lambda f: f"{np.mean(f.occlude_rate):.3f}" if f.occlude_rate else "-"))
    head = "".join(f"<th>{html.escape(s)}</th>" for s in facts)
    body = "".join(f"<tr><th>{html.escape(r)}</th>" + "".join(f"<td>{get(f)}</td>" for f in facts.values()) + "</tr>"
                   for r, get in rows)
    return f"<table><tr><th></th>{head}</tr>{body}</table>"


def write_report(out: Path) -> Path:
    """Under OUT's lock (waiting for a post that holds it), of the version it pins."""
    with OutLock(out, export=True):
        ds = Layout.pinned(out)
        with derived.writing(ds, ds.report_root) as w:
            index, plots = _write(ds)
            w.record = {"plots": plots}
    return index


def _write(ds: Layout) -> tuple[Path, list[str]]:
    folder = ds.report_root
    version = ds.published_version()
    facts = gather(ds)
    plots = _draw(folder, facts, _sampler_rooms(ds))
    figures = "\n".join(f"<h2 id='{n}'>{html.escape(t)}</h2><img src='{n}.png' alt='{html.escape(t)}'>"
                        f"<p>{html.escape(c)}</p>" for n, t, c in plots)
    page = ("<!doctype html><html lang='en'><meta charset='utf-8'>"
            f"<meta name='front-render-version' content='{html.escape(version or '')}'>"
            "<title>front-render dataset report</title><style>body{font-family:sans-serif;max-width:1000px;"
            "margin:auto;padding:1em}img{max-width:100%}td,th{padding:2px 10px;text-align:right}</style>"
            f"<h1>Dataset report</h1><p>{html.escape(str(ds.root.resolve()))} · annotation set "
            f"{html.escape(version or 'unversioned')} · <a href='../preview/index.html'>contact sheets</a></p>"
            f"{_EMPTY if not facts[ALL].images else ''}{_table(facts)}\n{figures}</html>")
    write_bytes(folder / "index.html", page.encode())
    return folder / "index.html", [n for n, _, _ in plots]


_EMPTY = ("<p><strong>This annotation set has no image</strong>: every plot below is empty (post's summary and "
          "failures.jsonl say why).</p>")


def is_current(ds: Layout) -> bool:
    """The report exists, whole, and describes the published annotation set."""
    try:
        made = read_json(ds.report_root / "report.json")
    except InputError:
        return False
    return (isinstance(made, dict) and made.get("version") == ds.published_version()
            and all((ds.report_root / f"{n}.png").is_file() for n, _, _ in PLOTS)
            and (ds.report_root / "index.html").is_file())


def ensure_report(out: Path) -> Path:
    ds = Layout.pinned(out)
    return ds.report_root / "index.html" if is_current(ds) else write_report(out)


