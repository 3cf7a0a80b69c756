#!/usr/bin/env python3
"""Markdown tables from `ssmg eval --json` outputs.

Usage: python3 docs/bench/results_table.py [--short] [LABEL=]RESULT.json [...]
Each file is the one JSON object `ssmg eval --json` printed for one method; LABEL, when
given, names the row instead of the method (for runs of one method with different
settings). --short prints only method, episodes, SR and SPL (the ObjectNav table, where
each episode is one subtask) and no per-index table.
"""
import json
import sys

args = sys.argv[1:]
short = "--short" in args
args = [a for a in args if a != "--short"]
rows = []
for arg in args:
    label, _, path = arg.rpartition("=")
    r = json.load(open(path))
    if label:
        r["method"] = label
    rows.append(r)
if short:
    print("| method | episodes | SR | SPL |")
    print("| --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['method']} | {r['episodes']} | {r['s_sr']:.3f} | {r['spl']:.3f} |")
    sys.exit(0)
print("| method | episodes | subtasks | s-SR | e-SR | SPL | object SR / SPL | description SR / SPL | image SR / SPL | VLM calls / subtask |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for r in rows:
    m = r["per_modality"]
    cell = lambda k: f"{m[k]['sr']:.3f} / {m[k]['spl']:.3f}"
    print(f"| {r['method']} | {r['episodes']} | {r['subtasks']} | {r['s_sr']:.3f} | {r['e_sr']:.3f} | {r['spl']:.3f} | "
          f"{cell('object')} | {cell('description')} | {cell('image')} | {r['vlm_calls_per_subtask']:.1f} |")
print()
print("| subtask index | " + " | ".join(r["method"] for r in rows) + " |")
print("| --- |" + " --- |" * len(rows))
n = max(len(r["per_index"]) for r in rows)
for i in range(n):
    cells = []
    for r in rows:
        p = r["per_index"][i] if i < len(r["per_index"]) else None
        cells.append(f"{p['sr']:.2f} / {p['spl']:.2f} (n={p['n']})" if p else "")
    print(f"| {i + 1} | " + " | ".join(cells) + " |")
