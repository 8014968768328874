"""`front-render report`: the page opened in a real headless Chromium (every plot there and decoded, its
numbers equal to pycocotools' counts), and a report never outliving the annotation set it describes."""

from __future__ import annotations

import shutil

import pytest
from PIL import Image
from pycocotools.coco import COCO

from front_render.cli import main
from front_render.consume.dataset_report import PLOTS
from front_render.core.paths import SPLITS, Layout

from .browser import INSTALL, Page, chromium

pytestmark = pytest.mark.skipif(chromium() is None, reason=f"no Chromium for the browser test: {INSTALL}")

_IMAGES = "Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth, i.naturalHeight])"
_TABLE = ("Object.fromEntries(Array.from(document.querySelectorAll('table tr')).slice(1).map(r => "
          "[r.cells[0].textContent, Array.from(r.cells).slice(1).map(c => c.textContent)]))")


@pytest.fixture
def dataset(fake_built, tmp_path) -> Layout:
    out = tmp_path / "ds"
    shutil.copytree(fake_built.root, out, symlinks=True)
    return Layout(out)


def test_the_report_opens_in_a_browser_with_every_plot_and_the_counts_of_pycocotools(dataset, tmp_path):
    assert main(["report", str(dataset.root)]) == 0
    with Page((dataset.report_root / "index.html").as_uri()) as page:
        images = page.evaluate(_IMAGES)
        table = page.evaluate(_TABLE)
        page.screenshot(tmp_path / "report.png")
    assert sorted(src for src, *_ in images) == sorted(f"{name}.png" for name, _, _ in PLOTS)
    broken = [src for src, complete, w, h in images if not (complete and w > 100 and h > 100)]
    assert not broken, f"images the browser could not show: {broken}"
    shot = Image.open(tmp_path / "report.png")
    assert shot.height > 8 * 300, "the screenshot does not hold the whole page of plots"
    columns = [s for s in SPLITS if dataset.annotations("instances", s).exists()] + ["all"]
    for k, split in enumerate(columns):
        cocos = [COCO(str(dataset.annotations("instances", s))) for s in (SPLITS if split == "all" else [split])]
        assert int(table["images"][k]) == sum(len(c.getImgIds()) for c in cocos), split
        assert int(table["things"][k]) == sum(len(c.getAnnIds()) for c in cocos), split
        usable = sum(1 for c in cocos for a in c.dataset["annotations"]
                     if a["valid_3d"] and not a["boundary"] and not a["iscrowd"])
        assert int(table["usable for shape"][k]) == usable, split


def test_a_post_that_publishes_another_set_removes_the_report_and_preview_makes_it_again(dataset):
    assert main(["report", str(dataset.root)]) == 0
    assert main(["post", str(dataset.root)]) == 0  # the same set: the report still describes it
    assert (dataset.report_root / "index.html").is_file()
    before = dataset.published_version()
    assert main(["post", str(dataset.root), "--min-visible-px", "40"]) == 0  # other iscrowd flags
    assert dataset.published_version() != before
    assert not dataset.report_root.exists(), "a report of the old annotation set survived the new one"
    assert main(["preview", str(dataset.root), "--max", "1"]) == 0
    index = dataset.root / "preview" / "index.html"
    with Page(index.as_uri()) as page:
        link = page.evaluate("document.querySelector('a[href*=\"report\"]').href")
    with Page(link) as page:
        version = page.evaluate("document.querySelector('meta[name=\"front-render-version\"]').content")
        images = page.evaluate(_IMAGES)
    assert version == dataset.published_version()
    assert all(complete and w > 100 for _, complete, w, _ in images) and len(images) == len(PLOTS)


def test_a_set_without_images_says_so_above_its_empty_plots(dataset, capsys):
    assert main(["post", str(dataset.root), "--min-visible-px", "1000000"]) == 1  # every view dropped
    said = capsys.readouterr()
    assert "has no image" in said.out + said.err
    assert main(["report", str(dataset.root)]) == 0
    page = (dataset.report_root / "index.html").read_text()
    assert "This annotation set has no image" in page
    assert all((dataset.report_root / f"{name}.png").is_file() for name, _, _ in PLOTS)
