"""`front-render export --format webdataset OUT`: the dataset as tar shards that cluster training streams
(the WebDataset convention: the files of one sample are consecutive members sharing a key).

Per image, key = its stem: `<key>.jpg` (the RGB as built), `<key>.depth.npy` and `<key>.layout_depth.npy`
(float32 metres, 0 = no surface), `<key>.panoptic.png` (COCO panoptic ids: the modal masks),
`<key>.normals.npy` / `<key>.albedo.png` when built, and `<key>.json`: the image entry with its
`instances` (modal RLE, 3D pose, model), `amodal` (amodal RLE, visible and invisible masks) and
`segments_info` records, exactly as in the annotation files. Shards go to `OUT/webdataset/<split>-NNNNNN.tar`
with `manifest.json` recording the annotation set they were made from; a post that publishes another set
removes them (publish.py), so they never describe an older dataset.
"""

from __future__ import annotations

import io
import itertools
import json
import tarfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..consume import coco_stream
from ..core import derived, outputs
from ..core.atomic import atomic_path
from ..core.config import SAMPLES_PER_SHARD
from ..core.jsonio import read_json
from ..core.paths import SPLITS, Layout


def _member(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mode, info.mtime = len(data), 0o644, 0  # reproducible: same dataset, same bytes
    tar.addfile(info, io.BytesIO(data))


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a, dtype=np.float32))
    return buf.getvalue()


def _sample(ds: Layout, split: str, image: dict, got: dict[str, list[dict]]) -> dict[str, bytes]:
    key = Path(image["file_name"]).stem
    files = {}
    for o in outputs.VIEW_OUTPUTS:  # the ones a sample carries (sample_key), when the build wrote them
        if o.sample_key is None or not outputs.written(image, o.kind):
            continue
        p = ds.path(o.kind, split, key)
        files[o.sample_key] = _npy(outputs.decode(o.kind, p)) if o.sample_key.endswith(".npy") else p.read_bytes()
    record = {**image, "instances": got["instances"], "amodal": got["amodal"],
              "segments_info": got["panoptic"][0]["segments_info"] if got["panoptic"] else []}
    files["json"] = json.dumps(record, ensure_ascii=False).encode()
    return {f"{key}.{ext}": data for ext, data in files.items()}


def export_webdataset(out: Path, samples_per_shard: int = SAMPLES_PER_SHARD, progress: bool = True) -> list[Path]:
    """Every split's shards and the manifest; shards of an earlier export that this one did not write are
    removed. Memory: one sample at a time (the annotation files are streamed, coco_stream.py)."""
    ds = Layout.pinned(out)
    ds.require()
    with derived.writing(ds, ds.webdataset_root) as w:
        written, per_split = _shards(ds, samples_per_shard, progress)
        w.record = {"samples_per_shard": samples_per_shard, "splits": per_split}
    return written


def _shards(ds: Layout, samples_per_shard: int, progress: bool) -> tuple[list[Path], dict[str, dict]]:
    folder = ds.webdataset_root
    written: list[Path] = []
    per_split: dict[str, dict] = {}
    counts = read_json(ds.dataset_info).get("counts", {})
    for split in SPLITS:
        bar = tqdm(total=counts.get(split, {}).get("images"), desc=f"webdataset {split}", unit="image",
                   disable=not progress)
        groups = coco_stream.split_groups(ds, split)
        k = n = 0
        while (first := next(groups, None)) is not None:  # one sample in memory at a time
            path = folder / f"{split}-{k:06d}.tar"
            with atomic_path(path) as tmp, tarfile.open(tmp, "w", format=tarfile.PAX_FORMAT) as tar:
                for im, got in itertools.chain([first], itertools.islice(groups, samples_per_shard - 1)):
                    for name, data in _sample(ds, split, im, got).items():
                        _member(tar, name, data)
                    n += 1
                    bar.update()
            written.append(path)
            k += 1
        bar.close()
        per_split[split] = {"samples": n, "shards": k, "urls": f"{split}-{{000000..{max(k - 1, 0):06d}}}.tar"}
    return written, per_split


def run(out: Path, a) -> list[Path]:
    """`export --format webdataset` (exporters.py)."""
    return export_webdataset(out, a.samples_per_shard)
