"""Camera sampler for houses without official cameras (`--views-per-room N`).

Per room with enough things: positions inside the room's floor polygon at a height in a range, a yaw
towards one of the room's pieces of furniture (jittered) and a small downward pitch. A candidate is
rejected when it stands above or inside furniture, is too close to geometry, sees the void or sees
too few things; the rest are scored by how much of the image is furniture and how many pieces it
shows. A furnished room is small and full in real houses, so when the strict rules find too few
views the sampler relaxes them step by step (RELAXATION: clearance, then view distance, then the
look-at) and the per-room report says which step it needed.
Deterministic by (seed, house, room). Ray casts use the stuff meshes and each model's box.
"""

from __future__ import annotations

import hashlib
import math
import random
import time
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from ..core import categories
from ..core.config import SamplerConfig
from ..core.conventions import inside_image, intrinsics, look_at, transform_points
from ..core.objio import bounds, box_corners
from ..core.raycast import RayScene
from ..core.scene import Scene
from ..load.cameras import View

_BOX_TRIS = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


# Each step keeps the ones before it and relaxes one more constraint; the first is the strict sampler.
RELAXATION: tuple[tuple[str, dict], ...] = (
    ("strict", {}),
    ("clearance", {"min_clearance": 0.2}),
    ("distance", {"min_view_distance": 0.4}),
    ("look-at", {"yaw_jitter_deg": 0.0, "min_coverage": 0.06, "min_things_seen": 1}),
)


@dataclass
class Geometry:
    tris: np.ndarray  # (M, 3, 3) world
    owner: np.ndarray  # (M,) thing index >= 0, -1 void object, -2 - category for stuff
    room_of_stuff: np.ndarray  # (M,) room id (object array) for stuff triangles, None otherwise
    boxes: dict[int, np.ndarray]  # thing index -> the 8 world corners of its model box
    rays: RayScene  # one Embree BVH over `tris`, built once per house


def scene_geometry(scene: Scene) -> Geometry:
    tris, owner, rooms, boxes = [], [], [], {}
    for m in scene.stuff:
        t = m.vertices[m.faces]
        tris.append(t)
        owner.append(np.full(len(t), -2 - m.category_id))
        rooms += [m.room] * len(t)
    for k, inst in enumerate(scene.instances):
        try:
            lo, hi = bounds(inst.raw_model)
        except (OSError, ValueError):
            continue  # unreadable model: the job spec skips it too
        c = transform_points(inst.object_to_world, box_corners(lo, hi))
        tris.append(c[_BOX_TRIS])
        boxes[k] = c
        owner.append(np.full(12, k if k < len(scene.things) else -1))
        rooms += [None] * 12
    tris = np.concatenate(tris)
    return Geometry(tris, np.concatenate(owner), np.array(rooms, dtype=object), boxes, RayScene(tris))


def _rng(seed: int, house: str, room: str) -> random.Random:
    return random.Random(int.from_bytes(hashlib.sha256(f"{seed}/{house}/{room}".encode()).digest()[:8], "little"))


def _floor_points(scene: Scene, room: str):
    tris = [m.vertices[m.faces] for m in scene.stuff if m.room == room and m.category_id == categories.FLOOR]
    if not tris:
        return None
    t = np.concatenate(tris)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    return t, area / area.sum() if area.sum() > 0 else None


def view_rays(w2c: np.ndarray, fov_y: float, aspect: float, grid: tuple[int, int]) -> np.ndarray:
    nx, ny = grid
    ty = math.tan(math.radians(fov_y) / 2)
    xs = (np.arange(nx) + 0.5) / nx * 2 - 1
    ys = (np.arange(ny) + 0.5) / ny * 2 - 1
    gx, gy = np.meshgrid(xs * ty * aspect, ys * ty)
    d = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)
    d = d @ w2c[:3, :3]  # camera -> world (R^T applied to row vectors)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def evaluate(geo: Geometry, pos: np.ndarray, w2c: np.ndarray, cfg: SamplerConfig, aspect: float, room: str):
    """(score, things seen) for a good candidate, else the reason it is rejected."""
    t, idx = geo.rays.first_hits(pos, AROUND)
    if not np.isfinite(t[8:]).all():
        return "no ceiling above or floor below"
    if t[:8].min() < cfg.min_clearance or t[8] < cfg.min_clearance:
        return "too close to a wall or furniture"
    below = idx[9]
    if geo.owner[below] != -2 - categories.FLOOR or geo.room_of_stuff[below] != room:
        return "above furniture or another room's floor"
    t, idx = geo.rays.first_hits(pos, view_rays(w2c, cfg.fov_y, aspect, cfg.grid))
    if not np.all(np.isfinite(t)):
        return "sees the void (window or hole)"
    if t.min() < cfg.min_view_distance:
        return "something too close in view"
    own = geo.owner[idx]
    seen = set(own[own >= 0].tolist())
    coverage = float(np.mean(own >= 0))
    if len(seen) < cfg.min_things_seen or coverage < cfg.min_coverage:
        return "too little furniture in view"
    # things whose whole box is in the image are the ones shape heads train on
    K = intrinsics(cfg.fov_y, 2 * aspect, 2.0)  # a unit-height image; only the ratios matter
    centered = sum(inside_image(K, transform_points(w2c, geo.boxes[k]), 2 * aspect, 2.0, 0.1) for k in seen)
    if centered == 0:
        return "no thing wholly in view"
    return coverage + 0.1 * min(centered, 5) + 0.02 * min(len(seen), 8), seen


AROUND = np.array([[math.cos(a), 0, math.sin(a)] for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
                  + [[0, 1.0, 0], [0, -1.0, 0]])


def _candidate(rng: random.Random, tris, weights, geo: Geometry, in_room: list[int], cfg: SamplerConfig):
    """A random position on the room's floor at camera height, aimed at one of its things."""
    ti = rng.choices(range(len(tris)), weights=weights)[0]
    a, b = rng.random(), rng.random()
    if a + b > 1:
        a, b = 1 - a, 1 - b
    p = tris[ti][0] + a * (tris[ti][1] - tris[ti][0]) + b * (tris[ti][2] - tris[ti][0])
    pos = np.array([p[0], p[1] + rng.uniform(*cfg.height), p[2]])
    aim = geo.boxes[rng.choice(in_room)].mean(0) - pos
    yaw = math.atan2(aim[0], aim[2]) + math.radians(rng.uniform(-cfg.yaw_jitter_deg, cfg.yaw_jitter_deg))
    pitch = math.radians(rng.uniform(*cfg.pitch_deg))
    d = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])
    return pos, yaw, look_at(pos, pos + d, [0, 1, 0])


def _diverse(cands: list[tuple], n: int) -> list[tuple]:
    """The best-scoring candidates, no two within 0.6 m and 30 degrees of yaw of each other."""
    chosen: list[tuple] = []
    for c in sorted(cands, key=lambda c: (-c[0], c[1])):
        _, _, pos, yaw, _ = c
        if any(np.linalg.norm(pos - p) < 0.6 and abs(math.remainder(yaw - y, 2 * math.pi)) < math.radians(30)
               for _, _, p, y, _ in chosen):
            continue
        chosen.append(c)
        if len(chosen) == n:
            break
    return chosen


def sample_views(scene: Scene, cfg: SamplerConfig, aspect: float, report: list | None = None) -> list[View]:
    """N views per room with enough things. `report` (when given) gets one entry per room: what was
    asked, what was found, and why candidates were rejected, so a short room says why."""
    geo = scene_geometry(scene)
    views: list[View] = []
    for room in scene.rooms:
        t0 = time.perf_counter()
        in_room = [k for k, t in enumerate(scene.things) if t.room == room.instance_id and k in geo.boxes]
        floor = _floor_points(scene, room.instance_id)
        entry = {"room": room.instance_id, "things": len(in_room), "asked": cfg.views_per_room, "found": 0}
        if len(in_room) < cfg.min_things_in_room or floor is None or floor[1] is None:
            entry["why"] = f"fewer than {cfg.min_things_in_room} things" if len(in_room) < cfg.min_things_in_room else "no floor"
            if report is not None:
                report.append(entry)
            continue
        tris, weights = floor
        rng = _rng(cfg.seed, scene.uid, room.instance_id)
        cands: list = []
        rejected: Counter[str] = Counter()
        tried, step_cfg = 0, cfg
        for step, relaxed in RELAXATION:
            entry["step"], step_cfg = step, replace(step_cfg, **relaxed)
            for _ in range(cfg.views_per_room * cfg.tries_per_view):
                pos, yaw, w2c = _candidate(rng, tris, weights, geo, in_room, step_cfg)
                r = evaluate(geo, pos, w2c, step_cfg, aspect, room.instance_id)
                if isinstance(r, str):
                    rejected[r] += 1
                else:
                    cands.append((r[0], tried, pos, yaw, w2c))
                tried += 1
            if len(_diverse(cands, cfg.views_per_room)) == cfg.views_per_room:
                break
        chosen = _diverse(cands, cfg.views_per_room)
        views += [View(len(views) + i, cfg.fov_y, c[4], 0.1, 100.0) for i, c in enumerate(chosen)]
        entry.update(found=len(chosen), tried=tried, good=len(cands),
                     seconds=round(time.perf_counter() - t0, 3), rejected=dict(rejected.most_common()))
        if len(chosen) < cfg.views_per_room:
            entry["why"] = (f"only {len(cands)} good candidates, {len(chosen)} of them distinct, after every "
                            "relaxation" if cands else f"every candidate rejected, mostly: {rejected.most_common(1)[0][0]}")
        if report is not None:
            report.append(entry)
    return views
