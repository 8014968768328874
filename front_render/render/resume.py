"""What a render run does with each house, decided before anything in OUT is touched.

A house is done when raw/<house>/DONE proves its files whole (sizes and checksums) and carries this
run's fingerprint: the settings plus the house's inputs by content (house_inputs). A complete house
made with other settings or inputs is refused, naming what changed, unless --rerender-changed; a
house OUT holds whose file left --front is refused unless --forget-missing; a failure of an earlier
run stays one until --retry-failed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from ..core import failures, fingerprint
from ..core.atomic import write_json
from ..core.errors import InputError, SettingsChangedError
from ..core.jsonio import read_object
from ..core.paths import Layout
from ..load.cameras import CameraFile, View
from ..load.house_inputs import InputDigests, NotAHouse, changed_inputs, list_houses
from .jobs import HouseIdentity
from .workers import HouseResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Resume:
    """What a rerun may do to what OUT already holds (each off by default: refuse and say which option)."""

    retry_failed: bool = False  # render the houses failures.jsonl lists again
    rerender_changed: bool = False  # render again the houses made with other settings or inputs
    forget_missing: bool = False  # drop the houses whose files left --front


@dataclass
class Plan:
    todo: list[str] = field(default_factory=list)
    done: list[HouseResult] = field(default_factory=list)  # complete, same fingerprint: skipped
    failed: list[HouseResult] = field(default_factory=list)  # bad file names, failures not retried
    changed: list[str] = field(default_factory=list)  # complete but made with other settings or inputs
    not_houses: dict[str, str] = field(default_factory=dict)  # JSON files of --front that are no house: skipped
    gone: dict[str, str] = field(default_factory=dict)  # houses OUT held whose files left --front: why


@dataclass
class Planner:
    """The fingerprints of a run and the plan they give; `identity(house)` is what its DONE will prove."""

    ds: Layout
    front: Path
    future: Path
    settings: dict  # fingerprint.settings_record: everything global that shapes the output
    model_info: dict
    cams: CameraFile | None
    sampled_always: bool  # every house gets sampled cameras (none from a camera file)
    expected: dict[str, str | None] = field(default_factory=dict)  # house -> fingerprint (None: fails to load)
    inputs: dict[str, dict] = field(default_factory=dict)  # house -> its inputs by content

    def __post_init__(self) -> None:
        self.settings_fp = fingerprint.digest(self.settings)
        # what the previous run recorded (settings.json): its settings and the houses OUT holds
        self.recorded: dict = read_object(self.ds.settings) if self.ds.settings.exists() else {}

    def views_of(self, h: str) -> list[View]:
        return self.cams.views(h) if self.cams is not None else []

    def identity(self, h: str) -> HouseIdentity:
        return HouseIdentity(self.settings_fp, self.expected.get(h) or "", self.inputs.get(h, {}))

    def plan(self, houses: list[str] | None, resume: Resume) -> Plan:
        """Decide every house; refuse a run that would mix settings in one OUT. Then record the run in
        settings.json and forget the houses that left --front (with --forget-missing)."""
        ds = self.ds
        digests = InputDigests(ds.input_digests)
        listed, bad_names = list_houses(self.front, houses)
        uids, not_houses = self._scan(listed, bad_names, digests)
        gone = self._gone(uids, digests, resume.forget_missing)
        plan = decide(ds, uids, bad_names, self.expected, resume.retry_failed)
        plan.not_houses, plan.gone = not_houses, gone
        stale = sorted(set(stale_houses(ds, self.settings_fp)) | set(plan.changed))
        if stale and not resume.rerender_changed:
            raise self._changed_error(stale)
        for h in sorted(set(stale) - set(plan.changed)):
            log.warning("house %s keeps its older settings (it is not selected); post will refuse it until it is "
                        "rendered again", h)
        plan.todo = sorted(plan.todo + plan.changed)
        self._record(plan, uids, digests)
        return plan

    def _record(self, plan: Plan, uids: list[str], digests: InputDigests) -> None:
        ds = self.ds
        for h, why in plan.gone.items():  # decided, nothing refused: now OUT may change
            log.warning("forgetting house %s (%s): its raw renders and dataset files are removed", h, why)
            ds.remove_house(h)
        failures.forget(ds.failures, set(plan.gone))
        known = self.recorded.get("houses", [])
        ds.raw_root.mkdir(parents=True, exist_ok=True)
        write_json(ds.settings, {"fingerprint": self.settings_fp, "settings": self.settings,
                                 "houses": sorted((set(known) - set(plan.gone)) | set(uids)),
                                 "future_root": str(self.future.resolve())}, indent=1)
        digests.save()
        for r in plan.failed:
            if r.stage == "load":  # bad file names: reported every run, recorded once
                failures.record_once(ds.failures, r.house, r.stage, r.reason)

    def _scan(self, uids: list[str], bad: dict[str, str], digests: InputDigests) -> tuple[list[str], dict[str, str]]:
        """(the houses, {file: why it is not a house}); wrong uids join `bad`."""
        good, not_houses = [], {}
        for h in uids:
            try:
                hf = digests.house(self.front / f"{h}.json")
            except NotAHouse as e:
                log.warning("%s", e)
                not_houses[f"{h}.json"] = str(e)
                continue
            except InputError as e:
                if e.field == "$.uid":  # a copy of another house, or a misnamed one: never a house of its own
                    bad[h] = str(e)
                else:  # unreadable: a damaged house, which fails when it is loaded and keeps its split slot
                    good.append(h)
                    self.expected[h] = None
                continue
            good.append(h)
            inputs = {"house": hf.digest, "models": digests.models(self.future, hf.jids, self.model_info)}
            try:
                inputs["views"] = "sampled" if self.sampled_always else fingerprint.views_digest(self.views_of(h))
                self.expected[h] = fingerprint.digest({"settings": self.settings_fp, **inputs})
            except InputError:
                self.expected[h] = None  # a bad camera entry: the house fails when it is loaded, with the reason
            self.inputs[h] = inputs
        return good, not_houses

    def _gone(self, uids: list[str], digests: InputDigests, forget_missing: bool) -> dict[str, str]:
        """{house OUT holds from an earlier run that is no longer a house of --front: why}."""
        known = self.recorded.get("houses", [])
        gone = {}
        for h in sorted(set(known) - set(uids)):
            path = self.front / f"{h}.json"
            try:
                digests.house(path)
            except NotAHouse as e:
                gone[h] = str(e)
            except InputError as e:
                if e.field == "$.uid" or not path.exists():
                    gone[h] = str(e)
        if gone and not forget_missing:
            h = next(iter(gone))
            raise InputError(self.front, "--front", f"{len(gone)} houses this OUT holds are no longer houses of "
                             f"this folder (e.g. {h}: {gone[h]}); restore them, or pass --forget-missing to remove "
                             "them from OUT")
        return gone

    def _changed_error(self, houses: list[str]) -> SettingsChangedError:
        ds = self.ds
        old = self.recorded.get("settings", {})
        diff = fingerprint.differences(old, self.settings) if old else []
        for h in houses if not diff else []:
            done = ds.raw(h).read_done() or {}
            diff += [f"house {h}: {x}" for x in changed_inputs(done.get("inputs") or {}, self.inputs.get(h, {}))]
        what = "; ".join(diff[:4]) if diff else "the house files, their models or their cameras changed"
        return SettingsChangedError(ds.root, "--out", f"{len(houses)} houses here (e.g. {houses[0]}) were rendered "
                                    f"with other settings or inputs ({what}); --rerender-changed renders them again "
                                    "with the new ones, or use another --out")


def decide(ds: Layout, uids: list[str], bad_names: dict[str, str], expected: dict[str, str | None],
           retry_failed: bool) -> Plan:
    """Each house: done (skipped), changed, to do (incomplete or new), or a failure not retried."""
    plan = Plan(failed=[HouseResult(n, "failed", reason=r, stage="load") for n, r in bad_names.items()])
    failed_before = {f["house"]: f for f in failures.read(ds.failures)}
    # a render that did not decode (a full disk, a dying node) is no verdict on the house: always again
    again = {h for h, f in failed_before.items() if f.get("stage") == "certify"}
    if retry_failed or again:
        failures.forget(ds.failures, (set(failed_before) if retry_failed else again) & set(uids))
        failed_before = {h: f for h, f in failed_before.items() if h not in again}
    for h in uids:
        raw = ds.raw(h)
        post_failed = failed_before.get(h, {}).get("stage") == "post"
        if raw.done.exists() and post_failed and retry_failed:  # complete, yet post could not read it
            log.warning("house %s: post could not read its raw output (%s); rendering it again", h,
                        failed_before[h].get("reason", "")[:200])
            plan.todo.append(h)
        elif raw.done.exists():  # (one post could not read stays done: post says so, naming --retry-failed)
            why = raw.verify()
            done = raw.read_done() or {}
            if why is None and expected[h] is not None and done.get("fingerprint") == expected[h]:
                plan.done.append(HouseResult(h, "skipped", reason="already rendered with these settings"))
            elif why is None:
                plan.changed.append(h)
            else:
                log.warning("house %s: its raw output is not complete (%s); rendering it again", h, why)
                plan.todo.append(h)
        elif h in failed_before and not retry_failed:
            f = failed_before[h]
            plan.failed.append(HouseResult(h, "failed", stage="earlier", reason=f"failed in an earlier run "
                                           f"({f.get('stage')}: {f.get('reason', '')[:300]}); --retry-failed retries it"))
        else:
            plan.todo.append(h)
    return plan


def stale_houses(ds: Layout, settings_fp: str) -> list[str]:
    """Houses in OUT whose complete raw output was made with other settings."""
    if not ds.raw_root.is_dir():
        return []
    out = []
    for done in sorted(ds.raw_root.glob("*/DONE")):
        d = ds.raw(done.parent.name).read_done()
        if d is not None and d.get("settings_fingerprint") != settings_fp:
            out.append(done.parent.name)
    return out
