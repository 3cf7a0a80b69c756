#!/usr/bin/env python3
"""Paired comparison of two methods on the same frozen episodes.

Usage: python3 docs/bench/paired.py RESULTS_DIR SET METHOD_A METHOD_B [--by-layout]

Reads RESULTS_DIR/SET_<method>/episodes.jsonl (an `ssmg eval --out` folder; the copies
in docs/bench/results/<commit>/ are gzipped) for both methods and matches subtasks by
episode id and index. Prints, for all subtasks, the
first of each episode and the later ones: how many only A and only B succeeded (the
discordant pairs of McNemar's test) and the mean SPL difference A - B with its standard
error. Pairing removes the episode-to-episode variance that the unpaired standard errors
in docs/results.md include. --by-layout splits by floorplan kind (generated house or
office, HouseExpo, Raster-to-Vector, ROS map).
"""
import collections
import math
import pathlib
import sys

from records import episodes


def kind(floorplan):
    if floorplan.endswith(".yaml"):
        return "ros"
    if floorplan.endswith(".json"):
        return "houseexpo"
    if floorplan.endswith(".txt"):
        return "r2v"
    return floorplan


def load(d):
    out = {}
    for e in episodes(d):
        for s in e["subtasks"]:
            out[(e["id"], s["index"])] = (s["success"], s["spl"], kind(e["floorplan"]))
    return out


def report(label, keys, a, b):
    if not keys:
        return
    only_a = sum(1 for k in keys if a[k][0] and not b[k][0])
    only_b = sum(1 for k in keys if b[k][0] and not a[k][0])
    d = [a[k][1] - b[k][1] for k in keys]
    mean = sum(d) / len(d)
    se = math.sqrt(sum((x - mean) ** 2 for x in d) / (len(d) - 1) / len(d)) if len(d) > 1 else 0.0
    print(f"| {label} | {len(keys)} | {only_a} | {only_b} | {mean:+.3f} ± {se:.3f} |")


args = [x for x in sys.argv[1:] if x != "--by-layout"]
by_layout = "--by-layout" in sys.argv
root, s, ma, mb = pathlib.Path(args[0]), args[1], args[2], args[3]
a, b = load(root / f"{s}_{ma}"), load(root / f"{s}_{mb}")
keys = sorted(k for k in a if k in b)
print(f"{s}: A = {ma}, B = {mb}\n")
print("| subtasks | n | only A succeeded | only B succeeded | SPL A - B |")
print("| --- | --- | --- | --- | --- |")
report("all", keys, a, b)
report("first of each episode", [k for k in keys if k[1] == 0], a, b)
report("later", [k for k in keys if k[1] > 0], a, b)
if by_layout:
    groups = collections.defaultdict(list)
    for k in keys:
        groups[a[k][2]].append(k)
    for g, ks in sorted(groups.items()):
        report(g, ks, a, b)
