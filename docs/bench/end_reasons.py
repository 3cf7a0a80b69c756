#!/usr/bin/env python3
"""How failed subtasks ended, per run: counts of the navigator's end reasons.

Usage: python3 docs/bench/end_reasons.py RUN_DIR [RUN_DIR ...]
Each RUN_DIR is an `ssmg eval --out` folder (it reads episodes.jsonl, or the gzipped copy
kept in docs/bench/results/). Reasons are counted by their tag (`end_tag`, the kind of the
navigator's last stage-change reason: `gave_up`, `revisited_all`, ...), shown with one
example of the reason's text. Records written before tags existed (the published runs up
to 2d576c5) are counted by their text with the numbers replaced by N.
Where the records have `target_in_memory`, each reason also says in how many of its
failures the navigator's object map held the target when the subtask ended; where they
have `at_look_alike` (records from b2210ff on), in how many the robot stopped at an
instance the goal's description fits as well as the target (a look-alike).
"""
import collections
import pathlib
import re
import sys

from records import episodes

for d in sys.argv[1:]:
    counts = collections.Counter()
    seen = collections.Counter()
    alike = collections.Counter()
    example = {}
    failed = total = 0
    for e in episodes(pathlib.Path(d)):
        for s in e["subtasks"]:
            total += 1
            if s["success"]:
                continue
            failed += 1
            reason = s.get("end_tag") or re.sub(r"\d+(\.\d+)?", "N", s.get("end_reason", "?"))
            counts[(s["end"], reason)] += 1
            example.setdefault(reason, s.get("end_reason", ""))
            if s.get("target_in_memory") is not None:
                seen[(reason, s["target_in_memory"])] += 1
            if s.get("at_look_alike"):
                alike[reason] += 1
    print(f"## {pathlib.Path(d).name}: {failed} of {total} subtasks failed")
    for (end, reason), n in counts.most_common(8):
        text = example.get(reason, "")
        print(f"- {n:4d}  {end}: {reason}" + (f" (e.g. \"{text}\")" if text and text != reason else ""))
        held = seen[(reason, True)]
        if held or seen[(reason, False)]:
            print(f"        target in the object map at the end: {held}, not: {seen[(reason, False)]}")
        if alike[reason]:
            print(f"        stopped at a look-alike of the target: {alike[reason]}")
    print()
