#!/usr/bin/env python3
"""How much faster than real time `ssmg replay` reads a bag.

Usage (from the workspace root, after `scripts/test` has made target/py-venv):

    target/py-venv/bin/python docs/bench/replay_speed.py [--frames 300] [--size 640x480] [--reps 3]

It renders --frames RGB-D frames at 15 Hz with the gridworld (`ssmg.sim`: a generated
house, the base turning and stepping forward), has rosbags write them as a rosbag2
MCAP bag (ssmg-ros2/tests/peer/write_bag.py: colour rgb8, depth 32FC1, camera info,
/tf, /tf_static), builds `ssmg` in release mode, and times `ssmg replay --json` --reps
times. Prints the median wall time against the bag's span.
"""

import argparse
import json
import math
import pathlib
import statistics
import subprocess
import sys
import tempfile

import numpy as np

import ssmg

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="ssmg-replay-bench-"))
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
        frames.append({"stamp_ns": 1_700_000_000_000_000_000 + round(i * 1e9 / 15),
                       "rgb": str(tmp / f"{i}.rgb"), "depth": str(tmp / f"{i}.depth"),
                       "base": list(f.base_pose)})
        base.act("forward" if i % 4 == 3 else "turn_left")
    fx, fy, cx, cy = cam.intrinsics
    manifest = {"out": str(tmp / "bag"), "frames": frames,
                "camera": {"width": w, "height": h, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                           "height_m": cam.height_m}}
    subprocess.run([sys.executable, str(ROOT / "ssmg-ros2/tests/peer/write_bag.py")],
                   input=json.dumps(manifest), text=True, check=True, capture_output=True)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "ssmg-examples", "--bin", "ssmg"],
                   cwd=ROOT, check=True)
    exe = ROOT / "target/release/ssmg"
    runs = []
    for _ in range(a.reps):
        out = subprocess.run([str(exe), "replay", str(tmp / "bag"), "--out", str(tmp / "out"), "--json"],
                             check=True, capture_output=True, text=True).stdout
        runs.append(json.loads(out))
    secs = statistics.median(r["seconds"] for r in runs)
    r = runs[0]
    size_mb = sum(p.stat().st_size for p in (tmp / "bag").glob("*.mcap")) / 1e6
    print(f"| frames | size | bag MB | bag span s | replay s (median of {a.reps}) | x real time | skeleton nodes |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print(f"| {r['frames']} | {w}x{h} | {size_mb:.0f} | {r['bag_seconds']:.1f} | {secs:.2f} | "
          f"{r['bag_seconds'] / secs:.1f} | {r['skeleton_nodes']} |")


if __name__ == "__main__":
    main()
