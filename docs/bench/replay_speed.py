#!/usr/bin/env python3
"""How much faster than real time `ssmg replay` reads a bag.

Usage (from the workspace root, after `scripts/test` has made target/py-venv):

    target/py-venv/bin/python docs/bench/replay_speed.py [--frames 1000] [--rate 30] [--size 640x480] [--reps 3]
        [--handheld SENSOR]

It renders --frames RGB-D frames at --rate Hz with the gridworld (`ssmg.sim`: a generated
house, the base turning and stepping forward), has rosbags write them as a rosbag2
MCAP bag (ssmg-ros2/tests/peer/write_bag.py: colour rgb8, depth 32FC1, camera info,
/tf, /tf_static), builds `ssmg` in release mode, and times `ssmg replay --json` --reps
times. With --handheld (ideal, structured-light or stereo) the frames are instead a
camera carried by hand with that sensor's flaws, rendered by the
`ssmg-ros2` example `handheld_frames` (30 Hz, rolled up to 8 degrees; a noisy sensor's
depth in 16UC1). Prints the median wall time against the bag's span, frames a second, and the
largest peak resident set of the runs (the kernel's ru_maxrss of each child).
"""

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile

import numpy as np

import ssmg

ROOT = pathlib.Path(__file__).resolve().parents[2]


def base_manifest(a, w: int, h: int, tmp: pathlib.Path) -> dict:
    """Frames of the gridworld's base turning and stepping forward, at --rate Hz."""
    world = ssmg.sim.World.generate("house", 4)
    cam = ssmg.sim.Camera(w, h)
    spec = ssmg.sim.generate_episodes(episodes=1, seed=2)["episodes"][0]
    start = ssmg.sim.Episode(spec, cam).start
    ep_world = ssmg.sim.Episode(spec, cam).world
    base = ssmg.sim.Base(ep_world, cam, start)
    frames = []
    for i in range(a.frames):
        f = base.observe()
        (tmp / f"{i}.rgb").write_bytes(np.ascontiguousarray(f.rgb).tobytes())
        (tmp / f"{i}.depth").write_bytes(np.asarray(f.depth, "<f4").tobytes())
        frames.append({"stamp_ns": 1_700_000_000_000_000_000 + round(i * 1e9 / a.rate),
                       "rgb": str(tmp / f"{i}.rgb"), "depth": str(tmp / f"{i}.depth"),
                       "base": list(f.base_pose)})
        base.act("forward" if i % 4 == 3 else "turn_left")
    fx, fy, cx, cy = cam.intrinsics
    return {"out": str(tmp / "bag"), "frames": frames,
            "camera": {"width": w, "height": h, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                       "height_m": cam.height_m}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--handheld", metavar="SENSOR")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="ssmg-replay-bench-"))
    if a.handheld:
        made = subprocess.run(["cargo", "run", "--release", "-q", "-p", "ssmg-ros2", "--example", "handheld_frames",
                               "--", "--frames", str(a.frames), "--size", a.size, "--sensor", a.handheld,
                               "--out", str(tmp)], cwd=ROOT, check=True, capture_output=True, text=True).stdout
        manifest = json.loads(pathlib.Path(made.strip()).read_text())
        a.rate = 30.0
    else:
        manifest = base_manifest(a, w, h, tmp)
    subprocess.run([sys.executable, str(ROOT / "ssmg-ros2/tests/peer/write_bag.py")],
                   input=json.dumps(manifest), text=True, check=True, capture_output=True)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "ssmg", "--bin", "ssmg"],
                   cwd=ROOT, check=True)
    exe = ROOT / "target/release/ssmg"
    runs, peak_kb = [], 0
    for _ in range(a.reps):
        child = subprocess.Popen([str(exe), "replay", str(tmp / "bag"), "--out", str(tmp / "out"), "--json"],
                                 stdout=subprocess.PIPE, text=True)
        out = child.stdout.read()
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            sys.exit(f"ssmg replay exited {child.returncode}")
        peak_kb = max(peak_kb, usage.ru_maxrss)
        runs.append(json.loads(out))
    secs = statistics.median(r["seconds"] for r in runs)
    r = runs[0]
    size_mb = sum(p.stat().st_size for p in (tmp / "bag").glob("*.mcap")) / 1e6
    print(f"| frames | size | rate | bag MB | bag span s | replay s (median of {a.reps}) | frames/s | x real time | peak RSS MB | skeleton nodes |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    print(f"| {r['frames']} | {w}x{h} | {a.rate:g} Hz | {size_mb:.0f} | {r['bag_seconds']:.1f} | {secs:.2f} | "
          f"{r['frames'] / secs:.0f} | {r['bag_seconds'] / secs:.1f} | {peak_kb / 1024:.0f} | {r['skeleton_nodes']} |")
    print(f"bag: {tmp / 'bag'}")


if __name__ == "__main__":
    main()
