#!/usr/bin/env python3
"""Compare ssmg-skeleton's full extraction against scikit-image and OpenCV-contrib.

Usage (from the workspace root):

    python3 docs/bench/skeleton_compare.py [--reps 9] [MAP.yaml ...]

It creates a virtual environment under target/bench-venv and installs
scikit-image and opencv-contrib-python-headless from PyPI into it (once), builds the
`ssmg` command in release mode, and for each map prints the median time of:
  - skimage.morphology.skeletonize (thinning only),
  - cv2.ximgproc.thinning, Zhang-Suen and Guo-Hall (thinning only),
  - `ssmg skeleton --json` (thinning + classification + graph + pruning),
all on the same free mask: the cells that a trinary reading of the ROS map marks free
(p < free_thresh), which is what `ssmg skeleton` reports as free_cells. Each time is
the median of --reps runs after one warm-up, in one process per tool.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
VENV = ROOT / "target" / "bench-venv"
DEFAULT_MAPS = ["willow_full_0.05", "nav2_warehouse"]


def ensure_venv():
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.check_call([sys.executable, "-m", "venv", str(VENV)])
    probe = "import skimage, cv2; cv2.ximgproc"
    if subprocess.call([str(py), "-c", probe], stderr=subprocess.DEVNULL) != 0:
        subprocess.check_call([str(py), "-m", "pip", "install", "-q", "scikit-image", "opencv-contrib-python-headless"])
    return py


def read_free_mask(yaml_path):
    """The free mask of a ROS map, row 0 at the top (as the PGM stores it)."""
    import numpy as np

    meta = {}
    for line in pathlib.Path(yaml_path).read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if ":" in line:
            k, v = line.split(":", 1)
            meta[k.strip()] = v.strip()
    image = pathlib.Path(yaml_path).parent / meta["image"]
    data = image.read_bytes()
    fields, pos = [], 2
    while len(fields) < 3:
        while data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos)
            continue
        start = pos
        while not data[pos : pos + 1].isspace():
            pos += 1
        fields.append(int(data[start:pos]))
    w, h, maxval = fields
    px = np.frombuffer(data[pos + 1 : pos + 1 + w * h], dtype=np.uint8).reshape(h, w).astype(np.float64)
    shade = px / maxval
    occ = shade if meta.get("negate", "0") in ("1", "true") else 1.0 - shade
    return occ < float(meta["free_thresh"])


def median_time(fn, reps):
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    n = len(times)
    return times[n // 2] if n % 2 else (times[n // 2 - 1] + times[n // 2]) / 2


def python_side(maps, reps):
    import cv2
    import numpy as np
    from skimage.morphology import skeletonize

    out = {}
    for name, path in maps:
        free = read_free_mask(path)
        img = free.astype(np.uint8) * 255
        out[name] = {
            "free_cells": int(free.sum()),
            "skimage_ms": median_time(lambda: skeletonize(free), reps),
            "opencv_zhangsuen_ms": median_time(lambda: cv2.ximgproc.thinning(img, thinningType=cv2.ximgproc.THINNING_ZHANGSUEN), reps),
            "opencv_guohall_ms": median_time(lambda: cv2.ximgproc.thinning(img, thinningType=cv2.ximgproc.THINNING_GUOHALL), reps),
            "skimage_px": int(skeletonize(free).sum()),
        }
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("maps", nargs="*")
    args = ap.parse_args()
    floorplans = pathlib.Path(os.environ.get("SSMG_FLOORPLANS", ROOT.parent / "shared" / "floorplans"))
    paths = args.maps or [str(floorplans / "ros_maps" / f"{m}.yaml") for m in DEFAULT_MAPS]
    maps = [(pathlib.Path(p).stem, p) for p in paths]
    if args.inner:
        print(json.dumps(python_side(maps, args.reps)))
        return
    py = ensure_venv()
    theirs = json.loads(subprocess.check_output([str(py), __file__, "--inner", "--reps", str(args.reps), *paths]))
    subprocess.check_call(["cargo", "build", "--release", "-q", "-p", "ssmg"], cwd=ROOT)
    ssmg = ROOT / "target" / "release" / "ssmg"
    print("| map | size | free cells | skimage skeletonize | OpenCV Zhang-Suen | OpenCV Guo-Hall | ssmg skeleton (full) | ssmg / skimage |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, path in maps:
        ours = json.loads(subprocess.check_output([str(ssmg), "skeleton", "--map", path, "--reps", str(args.reps), "--json"]))
        t = theirs[name]
        assert ours["free_cells"] == t["free_cells"], (name, ours["free_cells"], t["free_cells"])
        print(
            f"| {name} | {ours['width']} x {ours['height']} | {ours['free_cells']} | {t['skimage_ms']:.1f} ms "
            f"| {t['opencv_zhangsuen_ms']:.1f} ms | {t['opencv_guohall_ms']:.1f} ms | {ours['median_ms']:.1f} ms "
            f"| {ours['median_ms'] / t['skimage_ms']:.2f} |"
        )


if __name__ == "__main__":
    main()
