"""Consumer exports, 3D export and the Python API, checked in their consumers' conventions."""

import json
import os
import shutil

import numpy as np
import pytest
import trimesh
from pycocotools import mask as mask_utils
from scipy import io as sio
from scipy import ndimage

from front_render.cli import main
from front_render.consume.dataset import FrontPanoptic3D
from front_render.core import masks, objio
from front_render.core.paths import Layout
from front_render.core.records import usable_for_shape
from front_render.export.consumer_exports import export_cocoa, export_meshrcnn, outer_polygon
from front_render.export.glb_export import backproject, export_3d

from . import raster
from .test_seed_metrics import uncompressed


@pytest.fixture(scope="module")
def exported(fake_built, sample_data):
    export_meshrcnn(fake_built.root, sample_data / "3D-FUTURE-model")
    export_cocoa(fake_built.root)
    return fake_built


def test_meshrcnn_round_trip_lands_on_masks(exported):
    root = exported.root
    for split in ("train", "test"):
        d = json.loads((root / "annotations" / f"meshrcnn_{split}_all.json").read_text())
        amodal = {a["id"]: a for a in json.loads((root / "annotations" / f"amodal_{split}.json").read_text())["annotations"]}
        imgs = {i["id"]: i for i in d["images"]}
        assert d["annotations"]
        for a in d["annotations"]:
            im = imgs[a["image_id"]]
            assert (root / im["file_name"]).exists()
            v, t = objio.read_mesh(root / a["model"])
            assert np.abs(v).max() <= 0.5 + 1e-6  # (v - c) / (2 r_max)
            f, px, py = a["K"]
            assert (px, py) == (im["width"] / 2, im["height"] / 2)
            # Mesh R-CNN's ROI targets (box2D_to_cuboid3D) read a box corner u as X = (W-1-u-px) z/f in a +X
            # left, +Y up camera: a point projects to the corner coordinate px - 1 - f X/Z, i.e. to the pixel
            # whose centre is px - 1.5 - f X/Z. The one-pixel fold puts that on our mask exactly.
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = a["rot_mat"], a["trans_mat"]
            K = np.array([[-f, 0, px - 1.5], [0, -f, py - 1.5], [0, 0, 1]])
            sil = raster.silhouette(v, t, m, K, im["width"], im["height"])
            full = masks.decode(amodal[a["id"]]["segmentation"])
            assert (sil & full).sum() / (sil | full).sum() == 1.0
            from PIL import Image

            png = np.array(Image.open(root / a["segmentation"]))
            assert set(np.unique(png)) <= {0, 255}
            np.testing.assert_array_equal(png == 255, full)  # amodal boxes and masks by default
            assert a["bbox"] == amodal[a["id"]]["bbox"] and a["usable"] == usable_for_shape(amodal[a["id"]])
            vox = np.rot90(sio.loadmat(root / a["voxel"])["voxel"], k=3, axes=(1, 2))  # as read_voxel does
            ext = v.max(0) - v.min(0)
            occ = np.argwhere(vox)
            vext = occ.max(0) - occ.min(0) + 1
            np.testing.assert_allclose(vext / vext.max(), ext / ext.max(), atol=0.1)


def test_cocoa_file_reads_like_the_deocclusion_code(exported):
    root = exported.root
    for split in ("train", "test"):
        d = json.loads((root / "annotations" / f"cocoa_{split}.json").read_text())
        assert len(d["images"]) == len(d["annotations"]) > 0
        for im, ann in zip(d["images"], d["annotations"], strict=True):  # paired by position
            assert ann["image_id"] == im["id"] and ann["size"] == len(ann["regions"])
            regs = ann["regions"]
            assert sorted(r["order"] for r in regs) == list(range(1, len(regs) + 1))
            for r in regs:
                assert isinstance(r["segmentation"], list) and len(r["segmentation"]) >= 6
                poly = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects([r["segmentation"]], im["height"],
                                                                                  im["width"]))).astype(bool)
                full = masks.decode(r["amodal_mask"])
                lab, n = ndimage.label(ndimage.binary_fill_holes(full))
                biggest = lab == (np.argmax(np.bincount(lab.ravel())[1:]) + 1)
                np.testing.assert_array_equal(poly, biggest)
                vis = masks.decode(r["visible_mask"])
                assert not (vis & ~full).any()
            for pair in filter(None, ann["depth_constraint"].split(",")):
                a, b = (int(x) - 1 for x in pair.split("-"))
                vis_a = masks.decode(regs[a]["visible_mask"])
                inv_b = masks.decode(regs[b]["invisible_mask"])
                assert (vis_a & inv_b).any()


def test_outer_polygon_of_an_l_shape():
    m = np.zeros((6, 6), bool)
    m[1:5, 1:3] = True
    m[3:5, 3:5] = True
    poly = outer_polygon(m)
    assert len(poly) == 12  # six corners
    back = mask_utils.decode(mask_utils.merge(mask_utils.frPyObjects([poly], 6, 6))).astype(bool)
    np.testing.assert_array_equal(back, m)


def test_glb_has_points_and_meshes_aligned(fake_built, sample_data):
    paths = export_3d(fake_built.root, None, sample_data / "3D-FUTURE-model")
    assert paths
    root = fake_built.root
    d = json.loads((root / "annotations" / "instances_test.json").read_text())
    im = d["images"][0]
    glb = next(p for p in paths if p.stem == im["file_name"][:-4])
    scene = trimesh.load(glb)
    geoms = scene.dump() if hasattr(scene, "dump") else [scene]
    clouds = [g for g in geoms if isinstance(g, trimesh.PointCloud)]
    meshes = [g for g in geoms if isinstance(g, trimesh.Trimesh)]
    anns = [a for a in d["annotations"] if a["image_id"] == im["id"]]
    assert len(clouds) == 1 and len(clouds[0].vertices) > 100 and len(meshes) == len(anns)
    from front_render.core.exrio import read_depth

    pts = backproject(read_depth(root / im["depth_file"]), np.array(im["K"]))
    for a in anns:
        sel = masks.decode(a["segmentation"])
        lo, hi = None, None
        for mesh in meshes:
            c = pts[sel].mean(0)
            if np.all(c >= mesh.bounds[0] - 0.05) and np.all(c <= mesh.bounds[1] + 0.05):
                lo, hi = mesh.bounds
        assert lo is not None, a["id"]
        inside = np.all((pts[sel] >= lo - 0.02) & (pts[sel] <= hi + 0.02), axis=1)
        assert inside.mean() > 0.95


def test_python_api_and_torch_view(fake_built):
    import torch

    ds = FrontPanoptic3D(fake_built.root, "train")
    inst = json.loads((fake_built.root / "annotations" / "instances_train.json").read_text())
    assert len(ds) == len(inst["images"]) > 0
    r = ds[0]
    assert r.image().shape == (r.height, r.width, 3) and r.depth().shape == (r.height, r.width)
    ids = r.panoptic()
    for x in r.instances:
        seg = next(s for s in r.segments if s.get("instance_id") == x.id)
        np.testing.assert_array_equal(x.mask(), ids == seg["id"])
        assert not (x.mask() & ~x.amodal_mask()).any()
        assert x.model is not None and x.model.exists()
    tv = ds.torch()
    loader = torch.utils.data.DataLoader(tv, batch_size=2, collate_fn=tv.collate)
    batch = next(iter(loader))
    b = batch[0]
    n = len(ds[0].instances)
    assert b["image"].shape == (3, r.height, r.width) and b["image"].dtype == torch.float32
    assert b["masks"].shape == (n, r.height, r.width) and b["masks"].dtype == torch.bool
    assert b["boxes"].shape == (n, 4) and torch.all(b["boxes"][:, 2:] >= b["boxes"][:, :2])
    assert b["object_to_camera"].shape == (n, 4, 4)
    np.testing.assert_allclose(b["K"].numpy(), r.K, rtol=1e-6)


def test_torch_view_decodes_only_the_fields_asked_for(fake_built):
    import torch

    from front_render.consume.dataset import FIELDS, FrontPanoptic3D
    from front_render.core.errors import UsageError

    full = FrontPanoptic3D(fake_built.root, "train").torch()[0]
    light = FrontPanoptic3D(fake_built.root, "train", fields=("image", "instances")).torch()[0]
    assert {"depth", "layout_depth", "panoptic", "amodal_masks"} <= set(full)
    assert set(light) == {"image_id", "K", "world_to_camera", "image", "boxes", "labels", "masks",
                          "object_to_camera", "usable_for_shape", "iscrowd"}
    for k in light:  # the same tensors as the full sample, nothing else
        assert torch.equal(light[k], full[k]) if torch.is_tensor(light[k]) else light[k] == full[k]
    only_depth = FrontPanoptic3D(fake_built.root, "train", fields=("depth",)).torch()[0]
    assert set(only_depth) == {"image_id", "K", "world_to_camera", "depth"}
    with pytest.raises(UsageError, match="'rgb' is not one of"):
        FrontPanoptic3D(fake_built.root, "train", fields=("rgb",))
    assert "normals" in FIELDS and "albedo" in FIELDS


def _perfect(ds_root, split):
    inst = json.loads((ds_root / "annotations" / f"instances_{split}.json").read_text())
    return [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 1.0, "bbox": a["bbox"],
             "segmentation": a["segmentation"], "object_to_camera": a["object_to_camera"], "model": a["model"]}
            for a in inst["annotations"]]


def test_multi_object_evaluation_scores_perfect_predictions_at_one_and_sees_errors(fake_built, tmp_path, capsys,
                                                                                    caplog):
    from front_render.evaluate.evaluate import evaluate

    root = fake_built.root
    perfect = _perfect(root, "test")
    res = evaluate(root, perfect, "test")
    assert res["box_ap50"] == res["mask_ap50"] == res["mesh_ap50"] == res["box_ap"] == res["mask_ap"] == 1.0
    assert res["things"] == len(perfect) > 1 and 0 < res["usable_things"] <= res["things"]
    moved = json.loads(json.dumps(perfect))
    for p in moved:  # every placed mesh 0.5 m to the side: 2D stays perfect, 3D fails
        p["object_to_camera"][0][3] += 0.5
    res = evaluate(root, moved, "test")
    assert res["mask_ap50"] == 1.0 and res["mesh_ap50"] < 0.2
    half = perfect[::2]
    res = evaluate(root, half, "test")
    assert res["box_ap50"] < 1.0 and res["mesh_ap50"] < 1.0
    # the same detections with uncompressed RLE and polygon masks: the same scores
    plain = [p | {"segmentation": {"size": p["segmentation"]["size"], "counts": uncompressed(
        masks.decode(p["segmentation"]))}} for p in perfect]
    assert evaluate(root, plain, "test")["mask_ap50"] == 1.0
    polys = [p | {"segmentation": [_box_polygon(p["bbox"])]} for p in perfect]
    res = evaluate(root, polys, "test")
    assert res["box_ap50"] == 1.0 and 0 < res["mask_ap50"] <= 1.0
    (tmp_path / "p.json").write_text(json.dumps(perfect))
    assert main(["evaluate", str(root), str(tmp_path / "p.json")]) == 0
    assert json.loads(capsys.readouterr().out)["mesh_ap50"] == 1.0
    # a user's mistake: the train split's predictions scored against test
    (tmp_path / "train.json").write_text(json.dumps(_perfect(root, "train")))
    assert main(["evaluate", str(root), str(tmp_path / "train.json")]) == 2
    assert "predictions of another split" in caplog.text and "$[0].image_id" in caplog.text


def _box_polygon(b):
    x, y, w, h = b
    return [x, y, x + w, y, x + w, y + h, x, y + h]


def test_evaluate_scores_panoptic_and_layout_depth_predictions(fake_built, tmp_path):
    import shutil

    from front_render.core import exrio
    from front_render.evaluate.evaluate import evaluate

    root = fake_built.root
    pan = json.loads((root / "annotations" / "panoptic_test.json").read_text())
    shutil.copytree(root / "panoptic" / "test", tmp_path / "pred")
    (tmp_path / "pred.json").write_text(json.dumps({"annotations": pan["annotations"]}))
    inst = json.loads((root / "annotations" / "instances_test.json").read_text())
    for im in inst["images"]:
        gt = exrio.read_depth(root / im["layout_depth_file"])
        np.save(tmp_path / f"{im['file_name'][:-4]}.npy", gt)
    res = evaluate(root, None, "test", panoptic=tmp_path / "pred.json", layout_depth=tmp_path)
    assert res["panoptic"]["all"]["pq"] == pytest.approx(1.0) and res["panoptic"]["things"]["n"] > 0
    assert res["layout_depth"]["abs_rel"] == 0 and res["layout_depth"]["delta1"] == 1.0
    assert res["layout_depth"]["images"] == len(inst["images"])
    for im in inst["images"]:  # 30 % too far everywhere: no pixel within 1.25
        np.save(tmp_path / f"{im['file_name'][:-4]}.npy", 1.3 * exrio.read_depth(root / im["layout_depth_file"]))
    d = evaluate(root, None, "test", layout_depth=tmp_path)["layout_depth"]
    assert d["delta1"] == 0.0 and d["abs_rel"] == pytest.approx(0.3, rel=1e-5)
    first = pan["annotations"][0]  # one segment relabelled: PQ falls below 1
    first["segments_info"][0]["category_id"] = 1 if first["segments_info"][0]["category_id"] != 1 else 2
    (tmp_path / "pred.json").write_text(json.dumps({"annotations": pan["annotations"]}))
    assert evaluate(root, None, "test", panoptic=tmp_path / "pred.json")["panoptic"]["all"]["pq"] < 1.0


def test_voxelize_is_solid_and_keeps_the_models_extent():
    from front_render.export.consumer_exports import voxelize

    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    g = voxelize(box.vertices, box.faces, 33)  # pitch 2/32: 33 x 17 x 9 cell centres span the box
    assert g.shape == (33, 17, 9) and g.all()
    ball = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    g = voxelize(ball.vertices, ball.faces, 65).astype(bool)
    pitch = 2 / 64
    assert abs(g.sum() * pitch**3 / ball.volume - 1) < 0.1  # solid, not a shell
    assert not g[0, 0, 0] and g[32, 32, 32]


def _move_first_vertex(obj) -> None:
    lines = obj.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("v "))
    x, y, z = map(float, lines[k].split()[1:4])
    lines[k] = f"v {x + 3.0} {y} {z}"
    obj.write_text("\n".join(lines) + "\n")


def test_exports_never_describe_another_set_or_an_edited_model(fake_built, sample_data, tmp_path):
    out, future = tmp_path / "ds", tmp_path / "future"
    shutil.copytree(fake_built.root, out, symlinks=True)
    shutil.copytree(sample_data / "3D-FUTURE-model", future)
    ds = Layout(out)
    export = ["export", "--format", "meshrcnn", str(out), "--future", str(future)]
    assert main(export) == 0
    a = json.loads((out / "annotations" / "meshrcnn_train_all.json").read_text())["annotations"][0]
    before = (out / a["model"]).read_text()
    _move_first_vertex(future / a["jid"] / "raw_model.obj")
    assert main([*export, "--masks", "modal"]) == 0
    assert (out / a["model"]).read_text() != before, "the normalised model of an edited raw model was kept"
    docs = [json.loads(p.read_text()) for p in (out / "annotations").glob("meshrcnn_*_all.json")]
    wanted = {out / x["segmentation"] for d in docs for x in d["annotations"]}
    assert wanted and set(ds.masks_root.rglob("*.png")) == wanted, "masks of the earlier (amodal) export survived"
    assert main(["export-3d", str(out), "--all"]) == 0 and list(ds.export3d_root.rglob("*.glb"))
    assert main(["post", str(out)]) == 0  # the same set: the exports still describe it
    assert ds.masks_root.is_dir() and ds.export3d_root.is_dir()
    assert main(["post", str(out), "--min-visible-px", "40"]) == 0  # another set
    assert not ds.masks_root.exists() and not ds.export3d_root.exists(), "exports of the old set survived"


def test_a_model_exported_twice_is_the_same_bytes(tmp_path):
    """voxel.mat holds no time (scipy writes one into its header): two builds of one model are one file, and
    it still reads as Mesh R-CNN reads it."""
    from front_render.export.consumer_exports import write_model

    raw = tmp_path / "raw_model.obj"
    box = trimesh.creation.box((1.0, 0.5, 0.25))
    raw.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in box.vertices)
                   + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in box.faces))
    write_model(raw, tmp_path / "a", voxels=16)
    os.utime(raw, ns=(raw.stat().st_atime_ns, raw.stat().st_mtime_ns + 10**9))  # a later second: made again
    write_model(raw, tmp_path / "b", voxels=16)
    a, b = ((tmp_path / d / "voxel.mat").read_bytes() for d in "ab")
    assert a == b and b"Created on" not in a
    assert sio.loadmat(tmp_path / "a" / "voxel.mat")["voxel"].sum() > 0


def test_a_model_edited_in_place_is_read_again_by_the_same_process(tmp_path):
    obj = tmp_path / "raw_model.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert objio.read_mesh(obj)[0][1, 0] == 1.0
    _move_first_vertex(obj)
    assert objio.read_vertices(obj)[0, 0] == 3.0 and objio.read_mesh(obj)[0][0, 0] == 3.0


def test_the_reader_decodes_every_per_view_file_the_build_wrote(fake_built):
    from front_render.core import outputs

    r = FrontPanoptic3D(fake_built.root, "train")[0]
    built = {*outputs.ALWAYS, "normals", "albedo"}  # the fake build asks for --normals --albedo
    assert set(r.files) == built, "an optional file of a build without it, or one missing"
    for kind in built:
        a = r.read(kind) if outputs.BY_KIND[kind].decoder else None
        assert a is None or a.shape[:2] == (r.height, r.width), kind
    assert r.read("amodal_depth") is None and r.normal_path == r.files["normals"]
    assert np.array_equal(r.read("panoptic"), r.panoptic()) and (r.depth() > 0).any()
