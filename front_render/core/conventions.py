"""Frames, intrinsics and placement: the single module that pins docs/conventions.md.

World = 3D-FRONT house frame (metres, +Y up). Camera = OpenCV (x right, y down, z forward).
Blender = Z-up, reached by the proper rotation (x, y, z) -> (x, -z, y), never a y/z swap.
"""

from __future__ import annotations

import math

import numpy as np

# 3D-FRONT world -> Blender world. det = +1: a rotation, so nothing is mirrored.
FRONT_TO_BLENDER = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
# OpenCV camera axes -> Blender camera-local axes (Blender cameras look down -Z with +Y up).
OPENCV_TO_BLENDER_CAM = np.diag([1.0, -1.0, -1.0, 1.0])

CONVENTIONS = {
    "world_frame": "3D-FRONT house frame: metres, +Y up, floor at y=0, right-handed",
    "camera_frame": "OpenCV: x right, y down, z forward",
    "blender_frame": "(x, y, z) 3D-FRONT -> (x, -z, y) Blender (rotation, not a swap)",
    "K": "3x3 pixels, pixel centres at integer coordinates, cx=(W-1)/2, cy=(H-1)/2",
    "placement": "world = R(q) (scale * v_raw) + pos, q = [x, y, z, w], v_raw from raw_model.obj",
    "object_to_camera": "world_to_camera @ object_to_world; maps raw_model.obj coordinates to the camera",
    "fov": "official camera fov is the vertical field of view in degrees, kept at any resolution",
    "rgb": "Cycles linear radiance -> per-view exposure (the default, --exposure auto, and always under "
           "natural or mixed light: log-average luminance to 0.18, then the Reinhard curve with a logarithmic "
           "shoulder whose white clips at most 0.5 % of pixels; recorded in the image entry's `lighting`) or "
           "the seed's fixed extended Reinhard curve (white 4.0, --exposure fixed) -> sRGB OETF -> JPEG q95",
    "depth": "planar z along the optical axis, metres, float32 EXR channel Z, 0 = no surface",
    "depth_mm": "uint16 PNG, millimetres, 0 = no surface, clipped at 65.535 m",
    "layout_depth": "planar z of wall/floor/ceiling only, same encoding as depth",
    "boundary": "any vertex of the placed model projects outside the image or lies closer than near",
    "masks": "modal: the id pass's object index through the pixel centres (1 sample, no filter); amodal: "
             "the placed model's triangles ray cast in post through the same pixel centres, united with the "
             "modal mask (modal is inside amodal by construction)",
    "rle": "COCO compressed RLE, counts as str",
}


def markdown() -> str:
    """The table of CONVENTIONS in docs/conventions.md (tests/test_code_map.py keeps the two equal): the
    text every dataset_info.json carries, the records docs quote and the docs show is written once, here."""
    return "| | |\n|---|---|\n" + "".join(f"| `{k}` | {v} |\n" for k, v in CONVENTIONS.items())


def quat_to_matrix(q) -> np.ndarray:
    """3x3 rotation of a 3D-FRONT quaternion stored as [x, y, z, w] (normalised first)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 1e-12:
        raise ValueError("quaternion has zero norm")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def object_to_world(pos, rot, scale) -> np.ndarray:
    """4x4 T(pos) . R(q) . S(scale)."""
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(rot) @ np.diag([float(s) for s in scale])
    m[:3, 3] = [float(p) for p in pos]
    return m


def intrinsics(fov_y_deg: float, width: float, height: float) -> np.ndarray:
    """OpenCV K for a vertical field of view, square pixels, unshifted principal point."""
    f = (height / 2.0) / math.tan(math.radians(fov_y_deg) / 2.0)
    return np.array([[f, 0, (width - 1) / 2.0], [0, f, (height - 1) / 2.0], [0, 0, 1.0]])


def look_at(pos, target, up) -> np.ndarray:
    """world_to_camera (OpenCV axes) of a camera at pos looking at target."""
    pos, target, up = (np.asarray(v, dtype=float) for v in (pos, target, up))
    z = target - pos
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("camera target equals its position")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera up vector is parallel to the view direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z])
    m[:3, 3] = -m[:3, :3] @ pos
    return m


def camera_to_world(world_to_camera: np.ndarray) -> np.ndarray:
    r, t = world_to_camera[:3, :3], world_to_camera[:3, 3]
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ t
    return m


def blender_camera_matrix(world_to_camera: np.ndarray) -> np.ndarray:
    """matrix_world of the Blender camera object for an OpenCV world_to_camera."""
    return FRONT_TO_BLENDER @ camera_to_world(world_to_camera) @ OPENCV_TO_BLENDER_CAM


def blender_object_matrix(obj_to_world: np.ndarray) -> np.ndarray:
    """matrix_world of a Blender object whose mesh holds raw (3D-FRONT frame) coordinates."""
    return FRONT_TO_BLENDER @ obj_to_world


def transform_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=float)
    return pts @ m[:3, :3].T + m[:3, 3]


def project(K: np.ndarray, pts_cam: np.ndarray) -> np.ndarray:
    """Pixel coordinates (u, v) of camera-frame points (z > 0 assumed)."""
    uvw = pts_cam @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def inside_image(K: np.ndarray, pts_cam: np.ndarray, width: float, height: float, near: float) -> bool:
    """Every point lies at least `near` in front of the camera and projects into the image
    ([-0.5, W - 0.5] x [-0.5, H - 0.5]: pixel centres at integers). Not so = a boundary object."""
    if not np.all(pts_cam[:, 2] >= near):
        return False
    uv = project(K, pts_cam)
    return bool(np.all((uv >= -0.5) & (uv <= [width - 0.5, height - 0.5])))
