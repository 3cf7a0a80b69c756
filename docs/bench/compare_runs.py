#!/usr/bin/env python3
"""s-SR and SPL of two result folders side by side, one Markdown table per set.

Usage: python3 docs/bench/compare_runs.py BEFORE_DIR AFTER_DIR [SET ...]
Each folder holds the `<set>_<method>.json` objects of docs/bench/run_results.sh; SET
defaults to gen100 and real100. A method missing from either folder is left out.
"""
import json
import pathlib
import sys

METHODS = ["ssmg-lhp", "ssmg-lhp-norevisit", "ssmg-greedy", "semantic-greedy", "value-greedy"]
before, after = (pathlib.Path(a) for a in sys.argv[1:3])
sets = sys.argv[3:] or ["gen100", "real100"]
for s in sets:
    print(f"{s}:\n")
    print("| method | s-SR before | s-SR after | SPL before | SPL after |")
    print("| --- | --- | --- | --- | --- |")
    for m in METHODS:
        a, b = before / f"{s}_{m}.json", after / f"{s}_{m}.json"
        if not (a.exists() and b.exists()):
            continue
        ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
        print(f"| {m} | {ra['s_sr']:.3f} | {rb['s_sr']:.3f} | {ra['spl']:.3f} | {rb['spl']:.3f} |")
    print()
