#!/usr/bin/env python3
"""What the Python bindings cost, measured in one run.

Usage (from the workspace root):

    python3 docs/bench/python_bindings.py [--reps 5] [--episodes 3]

It creates a virtual environment under target/bench-venv (shared with
skeleton_compare.py), installs scikit-image, maturin and numpy there, and builds and
installs ./ssmg-py into it. Then:

1. A navigator step through Python against the same step in Rust: the same lifelong
   episodes (generated houses, simulated models, same seeds, so the same trajectories)
   run by `ssmg.sim.run_episode` (the Rust loop of `ssmg eval`) and by a Python loop
   (`Base.observe` -> `Navigator.step` -> `Base.act`, frames crossing into numpy and
   back). The Rust time has the episode's construction (timed separately) taken off.
   Reported per step, median of --reps interleaved runs, at 160x120 and 640x480.
2. `ssmg.skeleton` against `skimage.morphology.skeletonize` on the free mask of
   willow_full_0.05, median of --reps runs after one warm-up each.
"""

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
VENV = ROOT / "target" / "bench-venv"


def ensure_venv() -> pathlib.Path:
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                    "scikit-image", "maturin>=1.16,<2", "numpy>=1.24"], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                    "--no-build-isolation", "--force-reinstall", "--no-deps",
                    str(ROOT / "ssmg-py")], check=True,
                   env={**os.environ, "PATH": f"{VENV / 'bin'}{os.pathsep}{os.environ['PATH']}"})
    return py


def python_loop(ssmg, spec, camera_size, seed):
    cam = ssmg.sim.Camera(*camera_size)
    ep = ssmg.sim.Episode(spec, cam)
    run_seed = ssmg.sim.episode_seed(seed, spec["id"])
    base = ssmg.sim.Base(ep.world, cam, ep.start, seed=run_seed)
    x0, y0, x1, y1 = ep.world.bounds
    nav = ssmg.Navigator({"hfov_deg": cam.hfov_deg}, bounds=(x0 - 2, y0 - 2, x1 + 2, y1 + 2),
                         **base.models(seed=run_seed))
    k = cam.intrinsics
    steps, results = 0, []
    t = time.perf_counter()
    for i, g in enumerate(ep.goals):
        nav.next_goal(g.goal)
        while True:
            f = base.observe()
            c = nav.step(f.rgb, f.depth, f.world_from_camera, f.base_pose, k)
            base.act(c)
            steps += 1
            if c.end:
                break
        results.append((c.end == "stopped" and ep.distance_to_goal(i, base.pose[:2]) <= 0.5001, nav.steps))
    return time.perf_counter() - t, steps, results


def step_overhead(ssmg, reps, episodes, camera_size):
    specs = ssmg.sim.generate_episodes(episodes=episodes, seed=11, subtasks=(2, 3))["episodes"]
    rust, py, build = [], [], []
    total_steps = None
    for _ in range(reps):
        t = time.perf_counter()
        rust_steps = 0
        rust_results = []
        for spec in specs:
            recs = ssmg.sim.run_episode(spec, seed=0, camera=camera_size)
            rust_steps += sum(r["steps"] for r in recs)
            rust_results += [(r["success"], r["steps"]) for r in recs]
        rust.append(time.perf_counter() - t)
        t = time.perf_counter()
        for spec in specs:
            ssmg.sim.Episode(spec, ssmg.sim.Camera(*camera_size))
        build.append(time.perf_counter() - t)
        secs, steps, results = 0.0, 0, []
        for spec in specs:
            s, n, r = python_loop(ssmg, spec, camera_size, 0)
            secs, steps, results = secs + s, steps + n, results + r
        py.append(secs)
        if results != rust_results:
            sys.exit(f"the Python loop took another path than the Rust one: {results} vs {rust_results}")
        total_steps = steps
    r = (statistics.median(rust) - statistics.median(build)) / total_steps * 1e3
    p = statistics.median(py) / total_steps * 1e3
    return r, p, total_steps


def skeleton_speed(ssmg, reps):
    from skimage.morphology import skeletonize

    ros = ssmg.load_ros_map(ROOT.parent / "shared" / "floorplans" / "ros_maps" / "willow_full_0.05.yaml")
    free = ros.free
    ssmg.skeleton(free, ros.resolution_m)
    skeletonize(free)
    ours, read, theirs = [], [], []
    for _ in range(reps):
        t = time.perf_counter()
        ssmg.skeleton(free, ros.resolution_m)
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        skeletonize(free)
        theirs.append(time.perf_counter() - t)
        # The call again, then every node and edge read once as Python objects.
        t = time.perf_counter()
        sk = ssmg.skeleton(free, ros.resolution_m)
        for n in sk.nodes:
            n.row
        for e in sk.edges:
            e.a
        read.append(time.perf_counter() - t)
        del sk
    ms = lambda v: statistics.median(v) * 1e3
    return ms(ours), ms(read), ms(theirs), free.shape


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--skeleton-only", action="store_true",
                    help="time only ssmg.skeleton against skimage (part 2)")
    ap.add_argument("--no-install", action="store_true",
                    help="use the ssmg already installed in target/bench-venv")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if not a.inner:
        py = VENV / "bin" / "python" if a.no_install else ensure_venv()
        os.execv(str(py), [str(py), __file__, "--inner", "--reps", str(a.reps),
                           "--episodes", str(a.episodes)]
                 + (["--skeleton-only"] if a.skeleton_only else []))
    import ssmg

    if not a.skeleton_only:
        print("| camera | steps | Rust ms/step | Python ms/step | Python / Rust |")
        print("| --- | --- | --- | --- | --- |")
        for size in [(160, 120), (640, 480)]:
            r, p, n = step_overhead(ssmg, a.reps, a.episodes, size)
            print(f"| {size[0]}x{size[1]} | {n} | {r:.3f} | {p:.3f} | {p / r:.3f} |")
    ours, read, theirs, shape = skeleton_speed(ssmg, a.reps)
    print()
    print("| mask | ssmg.skeleton ms | + every node and edge read ms | skimage skeletonize ms "
          "| skimage / ssmg | skimage / (ssmg + read) |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(f"| willow_full_0.05 {shape[1]}x{shape[0]} | {ours:.1f} | {read:.1f} | {theirs:.1f} "
          f"| {theirs / ours:.2f} | {theirs / read:.2f} |")


if __name__ == "__main__":
    main()
