#!/usr/bin/env python3
"""A 3-D viewer of a streamed drive (docs/viewer.md), in the browser through viser.

    .venv/bin/python scripts/view_drive.py OUTPUT/<scene> [--scene SCENE_DIR] [--points N] [--port P]
                                           [--save FILE] [--check]

It reads the stream's files only (docs/streaming.md, "Outputs"; no model): drive.ply (the fused cloud,
subsampled to --points with a seeded draw), trajectory_<CAM>.tum (every camera's track and the pose of
every timestamp), poses.jsonl (which scene frame each timestamp is), depth/<CAM>/<frame>.png (the
per-timestamp depth, on the timeline) and stream_stats.json (world_from_drive, mode, units). With the
scene folder (given, or found beside the output), the frusta show the images the model saw and the
ground-truth trajectory from scene.json is drawn in the drive frame.

--check builds the same scene without waiting for a browser, reads back what a browser would be sent
(viser's scene serialization) and reports its nodes, point counts and poses, which must equal the TUM
files'; exit 1 on any mismatch. tests/python/test_view_drive.py runs the same read-back.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_POINTS = 500_000  # the fused cloud's budget: ~7.5 MB to the browser, smooth in three.js
DEFAULT_DEPTH_POINTS = 150_000  # the per-timestamp depth cloud's budget (all cameras together)
DEFAULT_SEED = 0
PATCH = 14  # the model's patch: the input height is rounded to it before the crop (trig/data/transforms.h)
ASSUMED_HFOV_DEG = 70.0  # the synthetic rig's field of view, for a drive without its scene
GT_COLOR = (40, 200, 90)
CAMERA_COLORS = [(230, 60, 50), (250, 150, 30), (200, 60, 200), (40, 120, 240), (20, 190, 210), (140, 90, 40),
                 (120, 120, 120), (240, 220, 40)]


class DriveError(Exception):
    """One line naming the file and the problem; main() prints it and exits 1."""


# ---------------------------------------------------------------------------------------------------
# The stream's files.

_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "uchar": "u1", "uint8": "u1",
              "char": "i1", "int8": "i1", "ushort": "<u2", "uint16": "<u2", "short": "<i2", "int16": "<i2",
              "uint": "<u4", "uint32": "<u4", "int": "<i4", "int32": "<i4"}


def ply_layout(path: Path) -> tuple[int, int, np.dtype]:
    """(header bytes, declared vertex count, vertex dtype) of a binary little-endian PLY."""
    if not path.is_file():
        raise DriveError(f"{path}: missing (the stream writes its fused cloud there)")
    with open(path, "rb") as f:
        head = f.read(4096)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        raise DriveError(f"{path}: not a PLY file or its header is truncated (no 'end_header' in the first 4 KB)")
    count, props, in_vertex = None, [], False
    for line in head[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] == "comment":
            continue
        if words[0] == "format" and words[1:2] != ["binary_little_endian"]:
            raise DriveError(f"{path}: format '{' '.join(words[1:])}' is not binary_little_endian")
        if words[0] == "element":
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
            elif count is not None:
                raise DriveError(f"{path}: element '{words[1]}' after the vertices is not supported")
        elif words[0] == "property" and in_vertex:
            if words[1] == "list" or words[1] not in _PLY_TYPES:
                raise DriveError(f"{path}: vertex property '{' '.join(words[1:])}' is not supported")
            props.append((words[2], _PLY_TYPES[words[1]]))
    names = [p[0] for p in props]
    if count is None or any(k not in names for k in ("x", "y", "z")):
        raise DriveError(f"{path}: the header has no 'element vertex' with x, y, z")
    return end + len(b"end_header\n"), count, np.dtype(props)


def read_ply(path: Path, budget: int, seed: int = DEFAULT_SEED) -> tuple[np.ndarray, np.ndarray, int]:
    """At most `budget` vertices of the cloud (a uniform draw without replacement, seeded), their colours
    (grey where the file has none) and the declared count. Bytes after the declared vertices are
    ignored: a run killed between writing vertices and their count leaves some."""
    offset, count, dtype = ply_layout(path)
    have = path.stat().st_size - offset
    if have < count * dtype.itemsize:
        raise DriveError(f"{path}: truncated: the header declares {count} vertices ({count * dtype.itemsize} bytes) "
                         f"but {have} bytes follow it")
    if count == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), 0
    verts = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=(count,))
    if count > budget:
        # Sorted indices read the memory map front to back.
        idx = np.sort(np.random.default_rng(seed).permutation(count)[:budget])
        verts = verts[idx]
    else:
        verts = np.array(verts)
    points = np.stack([verts["x"], verts["y"], verts["z"]], -1).astype(np.float32)
    names = dtype.names or ()
    if all(k in names for k in ("red", "green", "blue")):
        colors = np.stack([verts["red"], verts["green"], verts["blue"]], -1).astype(np.uint8)
    else:
        colors = np.full(points.shape, 200, np.uint8)
    finite = np.isfinite(points).all(-1)
    return points[finite], colors[finite], count


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """timestamps [N] (s), positions [N,3] and unit quaternions wxyz [N,4] of world_from_cam."""
    if not path.is_file():
        raise DriveError(f"{path}: missing (the stream writes one trajectory per camera)")
    rows = []
    for no, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        words = line.split()
        try:
            values = [float(w) for w in words]
        except ValueError:
            values = []
        if len(values) != 8 or not all(math.isfinite(v) for v in values):
            raise DriveError(f"{path}:{no}: expected 8 finite numbers (timestamp tx ty tz qx qy qz qw), got '{line[:80]}'")
        rows.append(values)
    if not rows:
        raise DriveError(f"{path}: no poses (an empty trajectory)")
    a = np.array(rows, np.float64)
    q = a[:, [7, 4, 5, 6]]
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if (np.abs(norm - 1) > 1e-6).any():
        raise DriveError(f"{path}: line {int(np.argmax(np.abs(norm - 1))) + 2}: the quaternion is not unit")
    return a[:, 0], a[:, 1:4], q / norm


def quat_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(np.asarray(wxyz, np.float64), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """wxyz [...,4] (w >= 0) of rotation matrices [...,3,3] (Shepperd's method, stable for every angle)."""
    R = np.asarray(R, np.float64)
    m = np.stack([np.trace(R, axis1=-2, axis2=-1), R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], -1)
    k = np.argmax(m, -1)
    out = np.empty(R.shape[:-2] + (4,))
    for i in range(4):
        sel = k == i
        r = R[sel]
        if i == 0:
            s = np.sqrt(1 + np.trace(r, axis1=-2, axis2=-1)) * 2
            q = [s / 4, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s]
        elif i == 1:
            s = np.sqrt(1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2]) * 2
            q = [(r[:, 2, 1] - r[:, 1, 2]) / s, s / 4, (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s]
        elif i == 2:
            s = np.sqrt(1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2]) * 2
            q = [(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s, s / 4, (r[:, 1, 2] + r[:, 2, 1]) / s]
        else:
            s = np.sqrt(1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2]) * 2
            q = [(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s, s / 4]
        out[sel] = np.stack(q, -1)
    out *= np.where(out[..., :1] < 0, -1.0, 1.0)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise DriveError(f"{path}: missing ({what})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DriveError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None


def read_timestamps(path: Path) -> list[tuple[int, int]]:
    """(frame, timestamp_us) per streamed timestamp, in order, from poses.jsonl (one line per view).
    A truncated last line (a run killed mid-write) ends the list."""
    out, seen = [], set()
    for no, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            key = (int(rec["frame"]), int(rec["timestamp_us"]))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            break
        if key not in seen:
            seen.add(key)
            out.append(key)
    return out


def numbered_pngs(folder: Path) -> list[int]:
    if not folder.is_dir():
        return []
    return sorted(int(p.stem) for p in folder.glob("*.png") if p.stem.isdigit())


# ---------------------------------------------------------------------------------------------------
# The scene (prepared format, datasets/README.md), for the images and the ground truth.

def find_scene(out: Path, name: str) -> Path | None:
    """A folder <name>/scene.json beside the output: the layouts of docs/streaming.md's example
    (stream_prior/<scene> next to data/drive/<scene>) and of OUT/<scene> next to scenes/<scene>."""
    for base in (out.parent, out.parent.parent, out.parent.parent.parent):
        for pattern in (f"{name}/scene.json", f"*/{name}/scene.json", f"*/*/{name}/scene.json"):
            for hit in sorted(base.glob(pattern)):
                if hit.parent.resolve() != out.resolve():
                    return hit.parent
    return None


def input_intrinsics(K: np.ndarray, w0: int, h0: int, width: int, height: int) -> tuple[np.ndarray, int, int]:
    """K of the model input (width × height) made from a w0 × h0 image, as trig/data/transforms.cpp makes
    it: resize to width keeping the aspect (height rounded to the patch), then centre crop or pad the rows.
    Returns (K', resized height, top offset of the crop (>0) or pad (<0))."""
    h1 = int(round(h0 * width / w0 / PATCH)) * PATCH  # Python's round: half to even, as std::nearbyint
    sx, sy = width / w0, h1 / h0
    k = np.array(K, np.float64).copy()
    k[0, 0] *= sx
    k[0, 1] *= sx
    k[0, 2] = sx * (K[0][2] + 0.5) - 0.5
    k[1, 1] *= sy
    k[1, 2] = sy * (K[1][2] + 0.5) - 0.5
    top = (h1 - height) // 2 if h1 > height else -((height - h1) // 2) if h1 < height else 0
    k[1, 2] -= top
    return k, h1, top


def umeyama_sim3(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """s, R, t minimising |dst − (s R src + t)|² (Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    return s, R, md - s * R @ ms


# ---------------------------------------------------------------------------------------------------
# The drive in memory.

@dataclass
class Camera:
    name: str
    position: np.ndarray  # [N,3] world_from_cam translation (drive frame, output units)
    wxyz: np.ndarray  # [N,4]
    K: np.ndarray  # [3,3] of the model input (the depth PNGs' pixels)
    K_assumed: bool
    gt: np.ndarray | None = None  # [N,4,4] ground-truth world_from_cam in the drive frame
    image_index: int = -1  # the camera's column in scene.json's lists
    resize: tuple[int, int, int, int] | None = None  # (w0, h0, resized height, top) of the scene's images


@dataclass
class Drive:
    out: Path
    stats: dict
    timestamps: np.ndarray  # [N] seconds, as the TUM files
    frames: list[int]  # [N] scene frame index of each timestamp
    cameras: list[Camera]
    points: np.ndarray
    colors: np.ndarray
    points_total: int
    budget: int
    width: int  # model input size (the depth PNGs')
    height: int
    scene_dir: Path | None = None
    scene: dict | None = None
    gt_note: str = ""
    notes: list[str] = field(default_factory=list)
    load_seconds: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.stats.get("scene", self.out.name))

    def unit(self) -> float:
        """A length for the glyphs: the median distance camera 0 travels per timestamp (units-free, so
        an aligned-mode drive in normalised units looks like a metric one)."""
        p = self.cameras[0].position
        step = np.linalg.norm(np.diff(p, axis=0), axis=1) if len(p) > 1 else np.zeros(0)
        step = step[step > 0]
        if len(step):
            return float(np.median(step))
        span = float(np.ptp(self.points, axis=0).max()) if len(self.points) else 0.0
        return span / 100 if span > 0 else 1.0


def load_drive(out: Path, scene_dir: Path | None = None, budget: int = DEFAULT_POINTS, seed: int = DEFAULT_SEED,
               find: bool = True) -> Drive:
    out = Path(out)
    if not out.is_dir():
        raise DriveError(f"{out}: not a folder (give OUTPUT/<scene> of a streamed drive)")
    t0 = time.perf_counter()
    stats = read_json(out / "stream_stats.json", "the stream writes it at its start; is this OUTPUT/<scene>?")
    names = stats.get("cameras")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise DriveError(f"{out / 'stream_stats.json'}: 'cameras' must be a non-empty list of camera names")
    tums = [read_tum(out / f"trajectory_{n}.tum") for n in names]
    notes = []
    # The cameras of a timestamp are appended one after the other: a kill between two leaves one more
    # row in the first files; keep the timestamps every camera has.
    n = min(len(t[0]) for t in tums)
    if any(len(t[0]) != n for t in tums):
        notes.append(f"trajectories of unequal length: the first {n} timestamps are shown")
    ts = tums[0][0][:n]
    for name, t in zip(names, tums):
        if np.abs(t[0][:n] - ts).max() > 1e-6:
            raise DriveError(f"{out / f'trajectory_{name}.tum'}: its timestamps differ from trajectory_{names[0]}.tum's")

    # Which scene frame each timestamp is: poses.jsonl says; else the scene's timestamps; else the
    # depth PNGs' numbers.
    frames = None
    if (out / "poses.jsonl").is_file():
        rows = read_timestamps(out / "poses.jsonl")
        if len(rows) >= n and all(abs(r[1] * 1e-6 - t) < 1e-5 for r, t in zip(rows, ts)):
            frames = [r[0] for r in rows[:n]]
        else:
            notes.append("poses.jsonl does not match the trajectories: frames taken from the scene or the depth PNGs")

    if scene_dir is None and find:
        scene_dir = find_scene(out, str(stats.get("scene", out.name)))
    scene = None
    if scene_dir is not None:
        scene_dir = Path(scene_dir)
        scene = read_json(scene_dir / "scene.json", "the prepared scene format, datasets/README.md")
        for key in ("cameras", "frames"):
            if not isinstance(scene.get(key), list):
                raise DriveError(f"{scene_dir / 'scene.json'}: '{key}' must be a list")
    if frames is None and scene is not None:
        by_ts = {int(f["timestamp_us"]): i for i, f in enumerate(scene["frames"])}
        frames = [by_ts.get(int(round(t * 1e6)), -1) for t in ts]
        if min(frames) < 0:
            raise DriveError(f"{scene_dir / 'scene.json'}: has no frame at timestamp {ts[frames.index(-1)]:.6f} s "
                             f"of trajectory_{names[0]}.tum (is it the drive's scene?)")
    if frames is None:
        pngs = numbered_pngs(out / "depth" / names[0])
        frames = pngs[:n] if len(pngs) >= n else list(range(n))
    t1 = time.perf_counter()

    # The model input size: the depth PNGs', else stream_stats.json's.
    width = height = 0
    first_png = out / "depth" / names[0] / f"{frames[0]:06d}.png"
    if first_png.is_file():
        from PIL import Image
        with Image.open(first_png) as im:
            width, height = im.size
    elif isinstance(stats.get("input_size"), list) and len(stats["input_size"]) == 2:
        height, width = (int(v) for v in stats["input_size"])
    else:
        notes.append("no depth PNGs and no input_size: frusta drawn 16:9")
        width, height = 518, 294

    cameras = []
    scene_cams = {c.get("name"): (i, c) for i, c in enumerate(scene["cameras"])} if scene else {}
    for ci, (name, (_, pos, q)) in enumerate(zip(names, tums)):
        cam = Camera(name, pos[:n], q[:n], np.eye(3), True)
        if name in scene_cams:
            idx, sc = scene_cams[name]
            K0 = np.array(sc["K"], np.float64)
            w0, h0 = int(sc["width"]), int(sc["height"])
            cam.K, h1, top = input_intrinsics(K0, w0, h0, width, height)
            cam.K_assumed, cam.image_index, cam.resize = False, idx, (w0, h0, h1, top)
        else:
            f = (width / 2) / math.tan(math.radians(ASSUMED_HFOV_DEG / 2))
            cam.K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
            if scene is not None:
                notes.append(f"{name}: not in {scene_dir / 'scene.json'}; its intrinsics are assumed")
        cameras.append(cam)
    if scene is None:
        notes.append(f"no scene folder: frusta show the depth, intrinsics assumed ({ASSUMED_HFOV_DEG:.0f}° horizontal)")

    drive = Drive(out, stats, ts, frames, cameras, np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), 0,
                  budget, width, height, scene_dir, scene, notes=notes)
    if scene is not None:
        add_ground_truth(drive)
    t2 = time.perf_counter()
    drive.points, drive.colors, drive.points_total = read_ply(out / "drive.ply", budget, seed)
    t3 = time.perf_counter()
    drive.load_seconds = {"poses": t1 - t0, "scene": t2 - t1, "cloud": t3 - t2}
    return drive


def add_ground_truth(drive: Drive) -> None:
    """scene.json's world_from_cam per view — a frame's own "world_from_cam" list where the cameras fire
    at different times (nuScenes), else world_from_ego · ego_from_cam, as data::world_from_cam reads it —
    into the drive frame through stream_stats.json's world_from_drive; with no prior (not metric) then by
    the Sim(3) of the camera centres onto the stream's, as trig_eval --drive scores it."""
    scene, path = drive.scene, drive.scene_dir / "scene.json"
    wfd = np.array(drive.stats.get("world_from_drive", np.eye(4)), np.float64)
    if wfd.shape != (4, 4):
        raise DriveError(f"{drive.out / 'stream_stats.json'}: 'world_from_drive' must be a 4×4 matrix")
    drive_from_world = np.linalg.inv(wfd)
    frames = scene["frames"]
    if max(drive.frames) >= len(frames) or min(drive.frames) < 0:
        raise DriveError(f"{path}: has {len(frames)} frames; the drive streamed frame {max(drive.frames)}")
    try:
        wfe = np.array([frames[f]["world_from_ego"] for f in drive.frames], np.float64)
    except (KeyError, TypeError, ValueError):
        drive.gt_note = "no ground truth: scene.json has no world_from_ego"
        return
    have = [c for c in drive.cameras if c.image_index >= 0]
    for cam in have:
        efc = np.array(scene["cameras"][cam.image_index]["ego_from_cam"], np.float64)
        poses = []
        for k, f in enumerate(drive.frames):
            own = frames[f].get("world_from_cam") if isinstance(frames[f], dict) else None
            poses.append(np.array(own[cam.image_index], np.float64) if own else wfe[k] @ efc)
        cam.gt = drive_from_world @ np.array(poses)
    if not have:
        drive.gt_note = "no ground truth: no camera of the drive is in scene.json"
        return
    if drive.stats.get("metric", True) is False:
        src = np.concatenate([c.gt[:, :3, 3] for c in have])
        dst = np.concatenate([c.position for c in have])
        s, R, t = umeyama_sim3(src, dst)
        for c in have:
            g = c.gt.copy()
            g[:, :3, :3] = R @ c.gt[:, :3, :3]
            g[:, :3, 3] = (s * (R @ c.gt[:, :3, 3].T)).T + t
            c.gt = g
        drive.gt_note = f"ground truth aligned by Sim(3) (scale {s:.4g}): the stream is not metric"
    else:
        err = np.concatenate([np.linalg.norm(c.gt[:, :3, 3] - c.position, axis=1) for c in have])
        drive.gt_note = f"ATE (camera centres, unaligned) {math.sqrt(float((err ** 2).mean())):.3f} {units(drive)}"


def units(drive: Drive) -> str:
    return "m" if drive.stats.get("metric", True) is not False else "units"


# ---------------------------------------------------------------------------------------------------
# Per-timestamp data.

def load_depth(drive: Drive, ci: int, i: int) -> np.ndarray | None:
    """Depth [H,W] in output units (PNG / 256, 0 = none), or None when the stream wrote no maps."""
    path = drive.out / "depth" / drive.cameras[ci].name / f"{drive.frames[i]:06d}.png"
    if not path.is_file():
        return None
    from PIL import Image
    with Image.open(path) as im:
        d = np.array(im).astype(np.float32) / 256.0
    return d


def depth_colours(depth: np.ndarray) -> np.ndarray:
    """A near-warm, far-cool colour map (inverse depth), for depth without its _color.png."""
    valid = depth > 0
    inv = np.where(valid, 1.0 / np.maximum(depth, 1e-6), 0)
    hi = np.percentile(inv[valid], 98) if valid.any() else 1.0
    x = np.clip(inv / max(hi, 1e-9), 0, 1)
    rgb = np.stack([np.clip(1.5 - abs(4 * x - 3), 0, 1), np.clip(1.5 - abs(4 * x - 2), 0, 1),
                    np.clip(1.5 - abs(4 * x - 1), 0, 1)], -1)
    return (rgb * 255).astype(np.uint8) * valid[..., None]


def load_depth_colour(drive: Drive, ci: int, i: int, depth: np.ndarray | None) -> np.ndarray | None:
    path = drive.out / "depth" / drive.cameras[ci].name / f"{drive.frames[i]:06d}_color.png"
    if path.is_file():
        from PIL import Image
        with Image.open(path) as im:
            return np.array(im.convert("RGB"))
    return depth_colours(depth) if depth is not None else None


def load_image(drive: Drive, ci: int, i: int) -> np.ndarray | None:
    """The scene's image of camera ci at timestamp i as the model saw it (resized, cropped or padded to
    the input size, so that it lies on the frustum exactly where the depth does)."""
    cam = drive.cameras[ci]
    if drive.scene is None or cam.image_index < 0:
        return None
    try:
        rel = drive.scene["frames"][drive.frames[i]]["images"][cam.image_index]
    except (IndexError, KeyError, TypeError):
        return None
    path = drive.scene_dir / rel
    if not path.is_file():
        if f"missing image {path}" not in drive.notes:
            drive.notes.append(f"missing image {path}")
        return None
    from PIL import Image
    w0, h0, h1, top = cam.resize
    with Image.open(path) as im:
        img = np.array(im.convert("RGB").resize((drive.width, h1), Image.BICUBIC))
    if top > 0:
        img = img[top:top + drive.height]
    elif top < 0 or h1 < drive.height:
        pad = np.full((drive.height, drive.width, 3), 255, np.uint8)  # white, as the model's pad
        pad[-top:-top + h1] = img
        img = pad
    return img


def backproject(depth: np.ndarray, K: np.ndarray, pose: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of depth > 0 in the drive frame, every `stride`-th pixel each way, and their pixel indices."""
    v, u = np.mgrid[0:depth.shape[0]:stride, 0:depth.shape[1]:stride]
    d = depth[v, u]
    keep = d > 0
    u, v, d = u[keep], v[keep], d[keep]
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], -1)
    return (cam @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32), (v, u)


def pose_matrix(cam: Camera, i: int) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(cam.wxyz[i])
    m[:3, 3] = cam.position[i]
    return m


# ---------------------------------------------------------------------------------------------------
# The viser scene.

@dataclass
class ViewerScene:
    server: object
    drive: Drive
    options: dict
    frusta: dict = field(default_factory=dict)
    handles: dict = field(default_factory=dict)  # scene node name -> handle, for the GUI's toggles
    gui: dict = field(default_factory=dict)
    frame: int = 0
    depth_points: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def set_frame(self, i: int) -> None:
        """Moves the frusta to timestamp i and shows its images and depth."""
        with self.lock:
            self._set_frame(int(i))

    def _set_frame(self, i: int) -> None:
        d, sc, o = self.drive, self.server.scene, self.options
        self.frame = i
        show_depth_image = o["frustum_image"] == "depth"
        depth_stride = max(1, math.ceil(math.sqrt(len(d.cameras) * d.width * d.height / max(1, o["depth_budget"]))))
        total = 0
        for ci, cam in enumerate(d.cameras):
            depth = load_depth(d, ci, i) if o["depth_cloud"] or show_depth_image or d.scene is None else None
            photo = load_image(d, ci, i)
            img = photo if photo is not None and not show_depth_image else load_depth_colour(d, ci, i, depth)
            fr = self.frusta[cam.name]
            fr.position = tuple(float(v) for v in cam.position[i])
            fr.wxyz = tuple(float(v) for v in cam.wxyz[i])
            if img is not None:
                fr.image = img
            name = f"/depth/{cam.name}"
            if o["depth_cloud"] and depth is not None:
                pts, (v, u) = backproject(depth, cam.K, pose_matrix(cam, i), depth_stride)
                # The depth colour map by default: the timestamp's depth stands out from the fused cloud's RGB.
                colour = photo if o["depth_colour"] == "image" else None
                if colour is None or colour.shape[:2] != depth.shape:
                    colour = load_depth_colour(d, ci, i, depth)
                # A pixel's footprint at the median depth: the points tile the surface they sample.
                size = float(np.median(depth[depth > 0])) / cam.K[0, 0] * depth_stride * o["size_factor"]
                self.handles[name] = sc.add_point_cloud(name, pts, colour[v, u], point_size=size,
                                                        precision="float32", point_shading="flat")
                total += len(pts)
            else:
                self.handles[name] = sc.add_point_cloud(name, np.zeros((0, 3), np.float32), (0, 0, 0),
                                                        precision="float32")
        self.depth_points = total
        if "timestamp_text" in self.gui:
            self.gui["timestamp_text"].content = self.timestamp_text()

    def timestamp_text(self) -> str:
        d, i = self.drive, self.frame
        return (f"timestamp {i + 1} / {len(d.timestamps)}: scene frame {d.frames[i]}, "
                f"t = {d.timestamps[i] - d.timestamps[0]:.2f} s; depth points {self.depth_points}")


VIEWS = ("overview", "follow")


def initial_view(drive: Drive, i: int, mode: str = "overview") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eye, target, up) of the browser's camera. overview: the whole drive from behind its start and
    above, looking at the middle of camera 0's track; follow: behind and above the rig at timestamp i,
    looking ahead along camera 0."""
    cam = drive.cameras[0]
    R = quat_to_matrix(cam.wxyz[i])
    c, fwd, down = cam.position[i], R[:, 2], R[:, 1]
    u = drive.unit()
    if mode == "follow":
        return c - 5.5 * u * fwd - 4.5 * u * down, c + 5 * u * fwd, -down
    down = quat_to_matrix(cam.wxyz[0])[:, 1]
    p = cam.position
    centre = (p.min(0) + p.max(0)) / 2
    ahead = p[-1] - p[0]
    ahead -= down * (ahead @ down)  # level: along the ground
    norm = np.linalg.norm(ahead)
    ahead = ahead / norm if norm > 1e-9 else quat_to_matrix(cam.wxyz[0])[:, 2]
    span = max(float(np.ptp(p, axis=0).max()), 10 * u)
    return centre - 0.45 * span * ahead - 0.75 * span * down, centre, -down


def set_view(view: "ViewerScene", mode: str) -> None:
    """Moves every connected browser's camera to the view."""
    eye, target, up = initial_view(view.drive, view.frame, mode)
    for client in view.server.get_clients().values():
        with client.atomic():
            client.camera.up_direction = tuple(float(v) for v in up)
            client.camera.position = tuple(float(v) for v in eye)
            client.camera.look_at = tuple(float(v) for v in target)


def build_scene(server, drive: Drive, frame: int = 0, frustum_image: str = "camera", depth_cloud: bool = True,
                depth_budget: int = DEFAULT_DEPTH_POINTS, gui: bool = True, view_mode: str = "follow") -> ViewerScene:
    """Adds the drive to a viser server: the cloud, the tracks, the poses of every timestamp, the ground
    truth, and the frusta and depth of timestamp `frame` (the timeline moves them)."""
    sc = server.scene
    u = drive.unit()
    options = {"frustum_image": frustum_image, "depth_cloud": depth_cloud, "depth_budget": depth_budget,
               "depth_colour": "depth map",
               # The stream's default voxel (0.2 m) in a metric drive; else a fraction of a timestamp's step.
               "point_size": 0.2 if drive.stats.get("metric", True) is not False else 0.07 * u, "size_factor": 1.0}
    view = ViewerScene(server, drive, options)
    R0 = quat_to_matrix(drive.cameras[0].wxyz[0])
    # "Up" is minus camera 0's y at the start (OpenCV axes: y down), the drive frame's own.
    sc.set_up_direction(tuple(float(v) for v in -R0[:, 1]))
    h = view.handles
    h["/cloud"] = sc.add_point_cloud("/cloud", drive.points, drive.colors, point_size=options["point_size"],
                                     precision="float32", point_shading="flat")
    for ci, cam in enumerate(drive.cameras):
        colour = CAMERA_COLORS[ci % len(CAMERA_COLORS)]
        if len(cam.position) > 1:
            seg = np.stack([cam.position[:-1], cam.position[1:]], 1)
            h[f"/trajectory/{cam.name}"] = sc.add_line_segments(f"/trajectory/{cam.name}", seg, colour, thickness=3.0,
                                                                thickness_units="screen")
        h[f"/poses/{cam.name}"] = sc.add_batched_axes(f"/poses/{cam.name}", cam.wxyz, cam.position,
                                                      axes_length=0.12 * u, axes_radius=0.008 * u)
        if cam.gt is not None and len(cam.gt) > 1:
            g = cam.gt[:, :3, 3]
            h[f"/ground_truth/{cam.name}"] = sc.add_line_segments(
                f"/ground_truth/{cam.name}", np.stack([g[:-1], g[1:]], 1), GT_COLOR, thickness=2.0,
                thickness_units="screen")
        K = cam.K
        fov = 2 * math.atan(drive.height / 2 / K[1, 1])
        view.frusta[cam.name] = h[f"/frusta/{cam.name}"] = sc.add_camera_frustum(
            f"/frusta/{cam.name}", fov=fov, aspect=drive.width / drive.height, scale=0.7 * u, color=colour,
            thickness=2.0, thickness_units="screen", jpeg_quality=85)
    view.set_frame(min(max(frame, 0), len(drive.timestamps) - 1))
    eye, target, up = initial_view(drive, view.frame, view_mode)
    server.initial_camera.position = tuple(float(v) for v in eye)
    server.initial_camera.look_at = tuple(float(v) for v in target)
    server.initial_camera.up = tuple(float(v) for v in up)
    if gui:
        add_gui(view)
    return view


def add_gui(view: ViewerScene) -> None:
    server, d = view.server, view.drive
    g = server.gui
    g.add_markdown(info_markdown(d))
    n = len(d.timestamps)
    view.gui["timestamp_text"] = g.add_markdown(view.timestamp_text())
    if n > 1:
        slider = g.add_slider("timestamp", min=0, max=n - 1, step=1, initial_value=view.frame)
        view.gui["slider"] = slider

        @slider.on_update
        def _(_):
            view.set_frame(slider.value)

        view.gui["play"] = g.add_checkbox("play", False)
        view.gui["fps"] = g.add_number("timestamps / s", 2.0, min=0.1, max=30.0, step=0.1)
    image = view.gui["frustum image"] = g.add_dropdown("frustum image", ("camera", "depth"), initial_value=view.options["frustum_image"])

    @image.on_update
    def _(_):
        view.options["frustum_image"] = image.value
        view.set_frame(view.frame)

    depth = view.gui["depth points"] = g.add_checkbox("depth points", view.options["depth_cloud"])

    @depth.on_update
    def _(_):
        view.options["depth_cloud"] = depth.value
        view.set_frame(view.frame)

    colour = view.gui["depth colour"] = g.add_dropdown("depth colour", ("depth map", "image"),
                                                       initial_value=view.options["depth_colour"])

    @colour.on_update
    def _(_):
        view.options["depth_colour"] = colour.value
        view.set_frame(view.frame)

    for label, prefix in (("fused cloud", "/cloud"), ("trajectories", "/trajectory"), ("poses", "/poses"),
                          ("ground truth", "/ground_truth"), ("frusta", "/frusta")):
        box = view.gui[label] = g.add_checkbox(label, True)

        def toggle(_, box=box, prefix=prefix):
            for name, handle in view.handles.items():
                if name.startswith(prefix + "/") or name == prefix:
                    handle.visible = box.value

        box.on_update(toggle)
    size = view.gui["point size"] = g.add_slider("point size", min=0.2, max=5.0, step=0.1, initial_value=1.0)
    base = view.options["point_size"]

    @size.on_update
    def _(_):
        view.handles["/cloud"].point_size = base * size.value
        view.options["size_factor"] = size.value
        view.set_frame(view.frame)

    for mode in VIEWS:
        button = view.gui[f"view {mode}"] = g.add_button(f"view: {mode}")
        button.on_click(lambda _, mode=mode: set_view(view, mode))


def info_markdown(d: Drive) -> str:
    st = d.stats
    lines = [f"**{d.name}**: {len(d.timestamps)} timestamps × {len(d.cameras)} cameras, mode {st.get('mode', '?')}, "
             f"{st.get('units', '?')}" + ("" if st.get("complete", True) else " (incomplete stream)"),
             f"cloud: {len(d.points):,} of {d.points_total:,} points shown (budget {d.budget:,}, seeded draw)"]
    if d.gt_note:
        lines.append(d.gt_note)
    lines += d.notes
    return "\n\n".join(lines)


def start_server(host: str, port: int, label: str | None = None):
    """A viser server; its banner (which names no scene) is replaced by our one line."""
    try:
        import viser
    except ImportError:
        raise DriveError(f"viser is not installed in {sys.executable} (pip install viser==1.1.1; docs/viewer.md)") from None
    with contextlib.redirect_stdout(io.StringIO()):
        return viser.ViserServer(host=host, port=port, label=label, verbose=False)


def stop_server(server) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def serve(drive: Drive, host: str, port: int, frame: int, seconds: float | None, save: Path | None,
          view_mode: str = "follow", depth_cloud: bool = True) -> None:
    t0 = time.perf_counter()
    server = start_server(host, port, f"TRIG drive {drive.name}")
    view = build_scene(server, drive, frame=frame, view_mode=view_mode, depth_cloud=depth_cloud)
    t1 = time.perf_counter()
    if save is not None:
        save_scene(server, save)
    loaded = sum(drive.load_seconds.values()) + (t1 - t0)
    print(f"view_drive: http://{host}:{server.get_port()}  ({drive.name}: {len(drive.points):,} of "
          f"{drive.points_total:,} points, {len(drive.timestamps)} timestamps × {len(drive.cameras)} cameras; "
          f"loaded in {loaded:.2f} s: poses {drive.load_seconds['poses']:.2f}, scene {drive.load_seconds['scene']:.2f}, "
          f"cloud {drive.load_seconds['cloud']:.2f}, viewer {t1 - t0:.2f})", flush=True)
    deadline = None if seconds is None else time.monotonic() + seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.05)
            play = view.gui.get("play")
            if play is not None and play.value:
                time.sleep(max(0.0, 1.0 / max(0.1, view.gui["fps"].value) - 0.05))
                view.gui["slider"].value = (view.frame + 1) % len(drive.timestamps)
    except KeyboardInterrupt:
        pass
    finally:
        stop_server(server)


def save_scene(server, path: Path) -> None:
    """The scene as built, at its timestamp: .html is a page that opens without Python; anything else
    is viser's .viser recording."""
    ser = server.get_scene_serializer()
    path = Path(path)
    if path.suffix.lower() in (".html", ".htm"):
        path.write_text(ser.as_html())
    else:
        path.write_bytes(ser.serialize())
    print(f"view_drive: wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


# ---------------------------------------------------------------------------------------------------
# Read-back: what a browser is sent.

def read_back(server) -> dict[str, dict]:
    """The scene nodes a newly connected browser would receive, decoded from viser's scene serialization
    (the .viser format: zstd of [u64 length][msgpack][8-aligned binary buffers]), each
    {"type", "props" (arrays decoded, flat), "position", "wxyz", "visible"}."""
    import msgspec
    import zstandard
    blob = server.get_scene_serializer().serialize()
    size = int.from_bytes(blob[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(blob[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    meta = msgspec.msgpack.decode(inner[8:8 + n])
    buffers, offset = [], 8 + n
    for length in meta["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(memoryview(inner)[offset:offset + length])
        offset += length

    def decode(v):
        if isinstance(v, dict) and "__binary_index" in v:
            return np.frombuffer(buffers[v["__binary_index"]], dtype=np.dtype(v["dtype"]))
        if isinstance(v, dict):
            return {k: decode(x) for k, x in v.items()}
        return v

    nodes: dict[str, dict] = {}
    for _, msg in meta["messages"]:
        kind, name = msg.get("type", ""), msg.get("name")
        if name is None:
            continue
        if kind == "RemoveSceneNodeMessage":
            nodes.pop(name, None)
        elif "props" in msg:
            nodes[name] = {"type": kind.removesuffix("Message"), "props": decode(msg["props"]),
                           "position": (0.0, 0.0, 0.0), "wxyz": (1.0, 0.0, 0.0, 0.0), "visible": True}
        elif name in nodes:
            node = nodes[name]
            if kind == "SetPositionMessage":
                node["position"] = tuple(msg["position"])
            elif kind == "SetOrientationMessage":
                node["wxyz"] = tuple(msg["wxyz"])
            elif kind == "SetSceneNodeVisibilityMessage":
                node["visible"] = bool(msg["visible"])
            elif kind == "SceneNodeUpdateMessage":
                node["props"].update(decode(msg["updates"]))
    return nodes


def expected_nodes(drive: Drive) -> list[str]:
    names = ["/cloud"]
    for cam in drive.cameras:
        names += [f"/poses/{cam.name}", f"/frusta/{cam.name}", f"/depth/{cam.name}"]
        if len(cam.position) > 1:
            names.append(f"/trajectory/{cam.name}")
            if cam.gt is not None:
                names.append(f"/ground_truth/{cam.name}")
    return names


def check_frames(n: int, count: int = 8) -> list[int]:
    """The timestamps the check steps the timeline to: the first, the last and some between."""
    return sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(n, count))))


def run_check(drive: Drive, tum_poses: dict | None = None, frames: list[int] | None = None,
              log=print) -> list[str]:
    """Builds the scene on a loopback server, reads it back and compares it with the drive's files;
    returns the failures (empty: all good). `tum_poses` ({camera: (positions [N,3], wxyz [N,4])}, e.g.
    parsed by the caller itself) default to the viewer's own parse of the TUM files."""
    failures = []

    def expect(ok: bool, what: str) -> None:
        if not ok:
            failures.append(what)
            log(f"  FAIL {what}")

    if tum_poses is None:
        tum_poses = {c.name: read_tum(drive.out / f"trajectory_{c.name}.tum")[1:] for c in drive.cameras}
    server = start_server("127.0.0.1", 0)
    try:
        t0 = time.perf_counter()
        view = build_scene(server, drive, gui=False)
        nodes = read_back(server)
        log(f"scene built and read back in {time.perf_counter() - t0:.2f} s: {len(nodes)} nodes")
        for name in sorted(nodes):
            node, extra = nodes[name], ""
            if node["type"] == "LineSegments":
                extra = f", {len(node['props']['points']) // 6} segments"
            elif "points" in node["props"]:
                extra = f", {len(node['props']['points']) // 3} points"
            if "batched_positions" in node["props"]:
                extra = f", {len(node['props']['batched_positions']) // 3} poses"
            log(f"  {name}: {node['type']}{extra}")
        for name in expected_nodes(drive):
            expect(name in nodes, f"scene node {name} is missing")
        for name in nodes:
            top = name.split("/")[1] if name.count("/") else name
            expect(top in ("cloud", "trajectory", "poses", "ground_truth", "frusta", "depth", "WorldAxes"),
                   f"unexpected scene node {name}")
        if failures:
            return failures
        # The cloud: the budget, and exactly the seeded draw.
        shown = len(nodes["/cloud"]["props"]["points"]) // 3
        expect(shown <= drive.budget, f"/cloud holds {shown} points, over the budget {drive.budget}")
        expect(shown == min(drive.budget, drive.points_total) or shown == len(drive.points),
               f"/cloud holds {shown} points, expected min(budget {drive.budget}, drive.ply's {drive.points_total})")
        pts = nodes["/cloud"]["props"]["points"].reshape(-1, 3)
        expect(np.array_equal(pts, drive.points), "/cloud points differ from drive.ply's draw")
        log(f"cloud: {shown:,} of {drive.points_total:,} points (budget {drive.budget:,})")
        # Every pose of every camera: the tracks and the axes hold float32 (what the browser draws).
        worst_t = worst_q = 0.0
        for cam in drive.cameras:
            pos, q = (np.asarray(a)[:len(drive.timestamps)] for a in tum_poses[cam.name])
            tol = 4 * np.finfo(np.float32).eps * max(1.0, float(np.abs(pos).max()))
            axes = nodes[f"/poses/{cam.name}"]["props"]
            ap = axes["batched_positions"].reshape(-1, 3).astype(np.float64)
            aq = axes["batched_wxyzs"].reshape(-1, 4).astype(np.float64)
            expect(len(ap) == len(pos), f"/poses/{cam.name}: {len(ap)} poses, trajectory_{cam.name}.tum has {len(pos)}")
            if len(ap) != len(pos):
                continue
            dt, dq = float(np.abs(ap - pos).max()), float((1 - np.abs((aq * q).sum(1))).max())
            worst_t, worst_q = max(worst_t, dt), max(worst_q, dq)
            expect(dt <= tol, f"/poses/{cam.name}: positions differ from the TUM file's by {dt:.3g} (> {tol:.3g})")
            expect(dq <= 1e-6, f"/poses/{cam.name}: orientations differ from the TUM file's (1 − |q·q'| = {dq:.3g})")
            if len(pos) > 1:
                seg = nodes[f"/trajectory/{cam.name}"]["props"]["points"].reshape(-1, 2, 3).astype(np.float64)
                want = np.stack([pos[:-1], pos[1:]], 1)
                expect(seg.shape == want.shape and float(np.abs(seg - want).max()) <= tol,
                       f"/trajectory/{cam.name}: the track differs from trajectory_{cam.name}.tum")
            if cam.gt is not None and len(cam.gt) > 1:
                seg = nodes[f"/ground_truth/{cam.name}"]["props"]["points"].reshape(-1, 2, 3).astype(np.float64)
                g = cam.gt[:, :3, 3]
                gtol = 4 * np.finfo(np.float32).eps * max(1.0, float(np.abs(g).max()))
                expect(seg.shape == (len(g) - 1, 2, 3) and float(np.abs(seg - np.stack([g[:-1], g[1:]], 1)).max()) <= gtol,
                       f"/ground_truth/{cam.name}: differs from scene.json mapped into the drive frame")
        log(f"poses: {len(drive.timestamps)} timestamps × {len(drive.cameras)} cameras equal the TUM files "
            f"(float32: |Δt| ≤ {worst_t:.2g}, 1 − |q·q'| ≤ {worst_q:.2g})")
        # The timeline: the frusta (float64) and the depth cloud at a few timestamps.
        frames = check_frames(len(drive.timestamps)) if frames is None else frames
        for i in frames:
            view.set_frame(i)
            nodes = read_back(server)
            for cam in drive.cameras:
                pos, q = (np.asarray(a) for a in tum_poses[cam.name])
                fr = nodes[f"/frusta/{cam.name}"]
                expect(np.allclose(fr["position"], pos[i], rtol=0, atol=1e-12) and
                       np.allclose(fr["wxyz"], q[i], rtol=0, atol=1e-12),
                       f"/frusta/{cam.name} at timestamp {i}: pose differs from trajectory_{cam.name}.tum's line {i + 1}")
                expect(fr["props"].get("_image_data") is not None or load_depth(drive, drive.cameras.index(cam), i) is None,
                       f"/frusta/{cam.name} at timestamp {i}: no image")
            expect(view.depth_points <= view.options["depth_budget"],
                   f"depth cloud at timestamp {i}: {view.depth_points} points, over its budget {view.options['depth_budget']}")
        log(f"timeline: frusta equal the TUM poses at timestamps {frames}; depth cloud ≤ {view.options['depth_budget']:,} points")
    finally:
        stop_server(server)
    return failures


# ---------------------------------------------------------------------------------------------------

def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="3-D viewer of a streamed drive (docs/viewer.md)")
    p.add_argument("drive", type=Path, help="OUTPUT/<scene> of a streamed drive (trig_infer --stream)")
    p.add_argument("--scene", type=Path, help="the scene folder (scene.json, images/): default, found beside DRIVE")
    p.add_argument("--no-scene", action="store_true", help="do not look for the scene folder")
    p.add_argument("--points", type=int, default=DEFAULT_POINTS, help=f"budget of the fused cloud (default {DEFAULT_POINTS})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the cloud's subsample")
    p.add_argument("--frame", type=int, default=0, help="the timeline's first timestamp (index into the stream)")
    p.add_argument("--no-depth", action="store_true", help="start with the timestamp's depth points hidden")
    p.add_argument("--view", choices=VIEWS, default="follow",
                   help="the browser's first view: behind the rig at --frame (follow), or the whole drive")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default loopback only)")
    p.add_argument("--port", type=int, default=8080, help="port (0: any free one; the next free one if taken)")
    p.add_argument("--seconds", type=float, help="stop the server after this many seconds (default: Ctrl-C)")
    p.add_argument("--save", type=Path, help="also write the scene: FILE.html (a standalone page) or FILE.viser")
    p.add_argument("--check", action="store_true", help="build the scene, read it back, report and exit")
    a = p.parse_args(argv)
    if a.points < 1:
        p.error("--points must be >= 1")
    try:
        drive = load_drive(a.drive, a.scene, a.points, a.seed, find=not a.no_scene)
        if a.check:
            print(f"view_drive --check {a.drive}: scene {drive.scene_dir or 'none'}; {drive.gt_note or 'no ground truth'}")
            for note in drive.notes:
                print(f"  note: {note}")
            failures = run_check(drive)
            status = "OK" if not failures else f"FAILED ({len(failures)})"
            print(f"view_drive --check: {status}: {len(drive.timestamps)} timestamps × {len(drive.cameras)} cameras, "
                  f"{len(drive.points):,} of {drive.points_total:,} points")
            return 0 if not failures else 1
        serve(drive, a.host, a.port, a.frame, a.seconds, a.save, a.view, not a.no_depth)
    except DriveError as e:
        print(f"view_drive: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
