#!/usr/bin/env python3
"""The drive viewer (scripts/view_drive.py, docs/viewer.md) on a streamed drive, read back as a browser
receives it:

    .venv/bin/python tests/python/test_view_drive.py DRIVE_OUT_DIR [SCENE_DIR]

- the scene nodes: the cloud, every camera's track, the poses of every timestamp, the frusta and the
  per-timestamp depth, and the ground truth when SCENE_DIR is given;
- the cloud: within its budget, exactly min(budget, drive.ply's count) points, all of them drive.ply's
  (the default budget and a small one);
- the poses: equal to the TUM files (parsed here, not by the viewer): every timestamp's axes and the
  tracks to float32, the frusta exactly at timestamps along the timeline;
- the ground truth: scene.json's world_from_ego · ego_from_cam mapped by world_from_drive (metric
  streams; a no-prior one is only checked for its nodes), and a frame's own per-camera world_from_cam
  where scene.json gives one;
- the depth on the timeline: as many points as the depth PNG has valid pixels (within its budget);
- errors: a truncated drive.ply and a missing TUM file give one line naming the file, exit 1;
- `view_drive.py --check` passes.

Needs viser in the Python running it (scripts/install_deps.sh installs it, optional; without it: exit 77,
a skip). Prints one summary line; exits 1 on any failure.
"""

import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
VIEWER = ROOT / "scripts" / "view_drive.py"


def load_viewer():
    spec = importlib.util.spec_from_file_location("view_drive", VIEWER)
    module = importlib.util.module_from_spec(spec)
    sys.modules["view_drive"] = module  # its dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


class Checks:
    def __init__(self):
        self.passed, self.failed = 0, []

    def __call__(self, ok, what):
        if ok:
            self.passed += 1
        else:
            self.failed.append(what)
            print(f"FAIL {what}", flush=True)
        return ok


def parse_tum(path):
    """positions [N,3], wxyz [N,4] (normalised), timestamps [N], from the file itself."""
    rows = [[float(w) for w in line.split()] for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    a = np.array(rows, np.float64).reshape(-1, 8)
    q = a[:, [7, 4, 5, 6]]
    return a[:, 1:4], q / np.linalg.norm(q, axis=1, keepdims=True), a[:, 0]


def ply_count(path):
    with open(path, "rb") as f:
        for line in f:
            if line.startswith(b"element vertex"):
                return int(line.split()[2])
            if line.startswith(b"end_header"):
                break
    raise ValueError(f"{path}: no vertex count")


def ply_points(path):
    data = path.read_bytes()
    start = data.index(b"end_header\n") + len(b"end_header\n")
    n = ply_count(path)
    rec = np.frombuffer(data, dtype=[("p", "<f4", 3), ("c", "u1", 3)], count=n, offset=start)
    return rec["p"]


def rows_in(a, b):
    """Whether every row of a (float32 [M,3]) is a row of b."""
    va = np.ascontiguousarray(a, np.float32).view("V12").ravel()
    vb = np.ascontiguousarray(b, np.float32).view("V12").ravel()
    return bool(np.isin(va, vb).all())


def frames_of(out):
    seen, frames = set(), []
    for line in (out / "poses.jsonl").read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            if rec["frame"] not in seen:
                seen.add(rec["frame"])
                frames.append(rec["frame"])
    return frames


def quat_matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def f32_tol(values):
    return 4 * np.finfo(np.float32).eps * max(1.0, float(np.abs(values).max()))


def run_cli(args):
    r = subprocess.run([sys.executable, str(VIEWER), *args], capture_output=True, text=True, timeout=600)
    return r.returncode, r.stdout, r.stderr


def main(argv):
    if len(argv) not in (2, 3):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    out = Path(argv[1])
    scene_dir = Path(argv[2]) if len(argv) == 3 else None
    try:
        vd = load_viewer()
    except ImportError as e:
        print(f"test_view_drive: cannot import {VIEWER}: {e}", file=sys.stderr)
        return 1
    if importlib.util.find_spec("viser") is None:
        # 77: CTest's usual SKIP_RETURN_CODE; the viewer is optional.
        print(f"test_view_drive: SKIPPED: viser is not installed in {sys.executable} (scripts/install_deps.sh; "
              f"docs/viewer.md)", file=sys.stderr)
        return 77
    for f in ("stream_stats.json", "drive.ply", "poses.jsonl"):
        if not (out / f).is_file():
            print(f"test_view_drive: {out / f}: missing (give OUTPUT/<scene> of a streamed drive)", file=sys.stderr)
            return 1
    if scene_dir is not None and not (scene_dir / "scene.json").is_file():
        print(f"test_view_drive: {scene_dir / 'scene.json'}: missing (give the drive's scene folder)", file=sys.stderr)
        return 1
    check = Checks()
    stats = json.loads((out / "stream_stats.json").read_text())
    cams = stats["cameras"]
    tum = {c: parse_tum(out / f"trajectory_{c}.tum") for c in cams}
    n = min(len(t[0]) for t in tum.values())
    declared = ply_count(out / "drive.ply")
    all_points = ply_points(out / "drive.ply")

    drive = vd.load_drive(out, scene_dir, find=False)
    check(len(drive.timestamps) == n, f"the viewer has {len(drive.timestamps)} timestamps, the TUM files {n}")
    check([c.name for c in drive.cameras] == cams, "the viewer's cameras differ from stream_stats.json's")
    server = vd.start_server("127.0.0.1", 0)
    try:
        view = vd.build_scene(server, drive, gui=True)
        nodes = vd.read_back(server)
        # Nodes.
        want = ["/cloud"] + [f"/{kind}/{c}" for c in cams for kind in ("poses", "frusta", "depth")]
        if n > 1:
            want += [f"/trajectory/{c}" for c in cams]
            if scene_dir is not None:
                want += [f"/ground_truth/{c}" for c in cams]
        for name in want:
            check(name in nodes, f"scene node {name} is missing (have: {', '.join(sorted(nodes))[:300]})")
        if check.failed:
            raise SystemExit(summary(check, out, "the scene lacks nodes"))
        types = {"cloud": "PointCloud", "trajectory": "LineSegments", "ground_truth": "LineSegments",
                 "poses": "BatchedAxes", "frusta": "CameraFrustum", "depth": "PointCloud"}
        for name in want:
            kind = types[name.split("/")[1]]
            check(nodes[name]["type"] == kind, f"{name} is a {nodes[name]['type']}, expected a {kind}")
        # The cloud.
        shown = nodes["/cloud"]["props"]["points"].reshape(-1, 3)
        check(len(shown) <= vd.DEFAULT_POINTS, f"/cloud: {len(shown)} points, over the budget {vd.DEFAULT_POINTS}")
        check(len(shown) == min(vd.DEFAULT_POINTS, declared),
              f"/cloud: {len(shown)} points, expected min({vd.DEFAULT_POINTS}, drive.ply's {declared})")
        check(rows_in(shown, all_points), "/cloud holds points that are not drive.ply's")
        # The poses of every timestamp (float32 in the browser).
        for c in cams:
            pos, q, _ = (a[:n] for a in tum[c])
            axes = nodes[f"/poses/{c}"]["props"]
            ap = axes["batched_positions"].reshape(-1, 3).astype(np.float64)
            aq = axes["batched_wxyzs"].reshape(-1, 4).astype(np.float64)
            if not check(ap.shape == pos.shape, f"/poses/{c}: {len(ap)} poses, trajectory_{c}.tum has {len(pos)}"):
                continue
            check(np.abs(ap - pos).max() <= f32_tol(pos), f"/poses/{c}: positions differ from trajectory_{c}.tum")
            check((1 - np.abs((aq * q).sum(1))).max() <= 1e-6, f"/poses/{c}: orientations differ from trajectory_{c}.tum")
            if n > 1:
                seg = nodes[f"/trajectory/{c}"]["props"]["points"].reshape(-1, 2, 3).astype(np.float64)
                ok = seg.shape == (n - 1, 2, 3) and np.abs(seg - np.stack([pos[:-1], pos[1:]], 1)).max() <= f32_tol(pos)
                check(ok, f"/trajectory/{c}: the track differs from trajectory_{c}.tum")
        # The ground truth, computed here from scene.json.
        if scene_dir is not None and n > 1 and stats.get("metric", True) is not False:
            scene = json.loads((scene_dir / "scene.json").read_text())
            frames = frames_of(out)[:n]
            drive_from_world = np.linalg.inv(np.array(stats["world_from_drive"], np.float64))
            by_name = {sc["name"]: sc for sc in scene["cameras"]}
            for c in cams:
                efc = np.array(by_name[c]["ego_from_cam"], np.float64)
                g = np.array([(drive_from_world @ np.array(scene["frames"][f]["world_from_ego"]) @ efc)[:3, 3]
                              for f in frames])
                seg = nodes[f"/ground_truth/{c}"]["props"]["points"].reshape(-1, 2, 3).astype(np.float64)
                ok = seg.shape == (n - 1, 2, 3) and np.abs(seg - np.stack([g[:-1], g[1:]], 1)).max() <= f32_tol(g)
                check(ok, f"/ground_truth/{c}: differs from scene.json's poses in the drive frame")
        # The timeline: frusta exactly at the TUM poses; the depth as the PNGs.
        from PIL import Image
        steps = sorted(set(int(round(x)) for x in np.linspace(0, n - 1, min(n, 5))))
        frames = frames_of(out)
        for i in steps:
            if "slider" in view.gui:
                view.gui["slider"].value = i  # as a user drags it: its callback moves the timeline
            else:
                view.set_frame(i)
            nodes = vd.read_back(server)
            check(view.frame == i, f"the timeline is at {view.frame}, not at {i}")
            total = 0
            for c in cams:
                fr = nodes[f"/frusta/{c}"]
                pos, q, _ = tum[c]
                check(np.allclose(fr["position"], pos[i], rtol=0, atol=1e-12) and
                      np.allclose(fr["wxyz"], q[i], rtol=0, atol=1e-12),
                      f"/frusta/{c} at timestamp {i}: {fr['position']} {fr['wxyz']} is not trajectory_{c}.tum's pose")
                png = out / "depth" / c / f"{frames[i]:06d}.png"
                # An image from the scene, else the depth colour map (none when --no-maps and no scene).
                check(fr["props"].get("_image_data") is not None or (scene_dir is None and not png.is_file()),
                      f"/frusta/{c} at timestamp {i}: no image")
                got = len(nodes[f"/depth/{c}"]["props"]["points"]) // 3
                total += got
                if png.is_file():
                    with Image.open(png) as im:
                        depth = np.array(im).astype(np.float64) / 256
                    valid = int((depth > 0).sum())
                    stride1 = len(cams) * depth.size <= vd.DEFAULT_DEPTH_POINTS
                    check(got == valid if stride1 else 0 < got <= valid,
                          f"/depth/{c} at timestamp {i}: {got} points, {png} has {valid} valid pixels")
                    # Its points lie at the depth along the camera's z axis.
                    pts = nodes[f"/depth/{c}"]["props"]["points"].reshape(-1, 3).astype(np.float64)
                    if len(pts):
                        z = (pts - pos[i]) @ quat_matrix(q[i])[:, 2]
                        lo, hi = depth[depth > 0].min(), depth.max()
                        tol = 1e-4 * max(1.0, hi) + f32_tol(pts)
                        check(z.min() >= lo - tol and z.max() <= hi + tol,
                              f"/depth/{c} at timestamp {i}: camera depth {z.min():.3f}..{z.max():.3f} outside {png}'s {lo:.3f}..{hi:.3f}")
            check(total <= vd.DEFAULT_DEPTH_POINTS, f"depth at timestamp {i}: {total} points, over {vd.DEFAULT_DEPTH_POINTS}")
        # The GUI's toggles reach the browser.
        view.gui["fused cloud"].value = False
        view.gui["trajectories"].value = False
        nodes = vd.read_back(server)
        check(not nodes["/cloud"]["visible"], "'fused cloud' off: /cloud is still visible")
        check(all(not nodes[f"/trajectory/{c}"]["visible"] for c in cams if n > 1), "'trajectories' off: a track is still visible")
        check(all(nodes[f"/frusta/{c}"]["visible"] for c in cams), "'trajectories' off hid a frustum")
        view.gui["fused cloud"].value = True
        check(vd.read_back(server)["/cloud"]["visible"], "'fused cloud' on again: /cloud is hidden")
    finally:
        vd.stop_server(server)

    # Cameras that fire at different times: a frame's own "world_from_cam" (nuScenes, prepared format)
    # is each view's ground truth, as data::world_from_cam reads it; here camera 0 of every frame is
    # moved 0.4 m along x in a copy of scene.json.
    if scene_dir is not None and stats.get("metric", True) is not False:
        with tempfile.TemporaryDirectory() as tmp:
            moved_dir = Path(tmp) / scene_dir.name
            shutil.copytree(scene_dir, moved_dir, ignore=shutil.ignore_patterns("images", "depth"))
            scene = json.loads((scene_dir / "scene.json").read_text())
            for fr in scene["frames"]:
                views = [np.array(fr["world_from_ego"]) @ np.array(sc["ego_from_cam"]) for sc in scene["cameras"]]
                views[0][0, 3] += 0.4
                fr["world_from_cam"] = [v.tolist() for v in views]
            (moved_dir / "scene.json").write_text(json.dumps(scene))
            plain = vd.load_drive(out, scene_dir, find=False)
            moved = vd.load_drive(out, moved_dir, find=False)
            first = next(i for i, c in enumerate(moved.cameras) if c.image_index == 0)
            other = next((i for i, c in enumerate(moved.cameras) if c.image_index > 0), None)
            wfd = np.array(stats["world_from_drive"], np.float64)
            shift = np.linalg.inv(wfd)[:3, :3] @ np.array([0.4, 0, 0])
            d = moved.cameras[first].gt[:, :3, 3] - plain.cameras[first].gt[:, :3, 3]
            check(np.abs(d - shift).max() < 1e-9, "a frame's own world_from_cam is not camera 0's ground truth")
            if other is not None:
                check(np.abs(moved.cameras[other].gt - plain.cameras[other].gt).max() < 1e-9,
                      "a frame's own world_from_cam moved another camera's ground truth")

    # A small budget: exactly that many points, all drive.ply's, the same for the same seed.
    small = min(1000, max(1, declared // 2)) if declared > 1 else 1
    p1 = vd.read_ply(out / "drive.ply", small, seed=7)[0]
    p2 = vd.read_ply(out / "drive.ply", small, seed=7)[0]
    check(len(p1) == min(small, declared), f"--points {small}: {len(p1)} points")
    check(np.array_equal(p1, p2), f"--points {small}: the same seed drew different points")
    check(rows_in(p1, all_points), f"--points {small}: points that are not drive.ply's")

    # Errors: one line naming the file, exit 1.
    with tempfile.TemporaryDirectory() as tmp:
        bad = Path(tmp) / out.name
        bad.mkdir()
        for f in ["stream_stats.json", "poses.jsonl"] + [f"trajectory_{c}.tum" for c in cams]:
            if (out / f).is_file():
                shutil.copy(out / f, bad / f)
        head = (out / "drive.ply").read_bytes()
        cut = head.index(b"end_header\n") + len(b"end_header\n") + 15 * max(0, declared - 1) + 7
        (bad / "drive.ply").write_bytes(head[:cut] if declared > 0 else head + b"")
        if declared > 0:
            rc, _, err = run_cli([str(bad), "--no-scene", "--check"])
            lines = err.strip().splitlines()
            check(rc == 1 and len(lines) == 1 and "drive.ply" in err and "truncated" in err,
                  f"a truncated drive.ply: exit {rc}, stderr {err.strip()[:300]!r}")
        (bad / "drive.ply").write_bytes(head)
        (bad / f"trajectory_{cams[-1]}.tum").unlink()
        rc, _, err = run_cli([str(bad), "--no-scene", "--check"])
        lines = err.strip().splitlines()
        check(rc == 1 and len(lines) == 1 and f"trajectory_{cams[-1]}.tum" in err and "missing" in err,
              f"a missing TUM file: exit {rc}, stderr {err.strip()[:300]!r}")
        (bad / "drive.ply").unlink()
        shutil.copy(out / f"trajectory_{cams[0]}.tum", bad / f"trajectory_{cams[-1]}.tum")
        rc, _, err = run_cli([str(bad), "--no-scene", "--check"])
        check(rc == 1 and len(err.strip().splitlines()) == 1 and "drive.ply" in err and "missing" in err,
              f"a missing drive.ply: exit {rc}, stderr {err.strip()[:300]!r}")

    # The command-line check.
    rc, stdout, err = run_cli([str(out), "--check"] + (["--scene", str(scene_dir)] if scene_dir else ["--no-scene"]))
    last = stdout.strip().splitlines()[-1] if stdout.strip() else ""
    check(rc == 0 and last.startswith("view_drive --check: OK"),
          f"view_drive.py --check: exit {rc}: {last or err.strip()[-300:]}")
    return summary(check, out, f"{len(want)} scene nodes, cloud {min(vd.DEFAULT_POINTS, declared):,} of {declared:,} points, "
                               f"{n} timestamps × {len(cams)} cameras, poses equal the TUM files"
                               + ("" if scene_dir is None or n < 2 else ", ground truth checked" if stats.get("metric", True) is not False
                                  else ", ground-truth nodes present (Sim(3)-aligned: not compared)"))


def summary(check, out, what):
    if check.failed:
        print(f"test_view_drive: FAILED {len(check.failed)} of {len(check.failed) + check.passed} checks on {out}: "
              f"{check.failed[0]}")
        return 1
    print(f"test_view_drive: OK: {check.passed} checks on {out}: {what}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
