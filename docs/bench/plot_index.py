#!/usr/bin/env python3
"""SR and SPL against the subtask index, one line per method, from `ssmg eval --json`.

Usage (from the workspace root, after docs/bench/run_results.sh):

    python3 docs/bench/plot_index.py RESULTS_DIR OUT.png

It reads RESULTS_DIR/gen100_<method>.json and RESULTS_DIR/real100_<method>.json and
draws a 2 x 2 figure (rows: generated and real layouts; columns: SR and SPL). Indices
with fewer than 10 subtasks are left out (too few to read a rate from). It installs
matplotlib from PyPI into target/bench-venv when the running Python lacks it, and runs
itself again there.
"""

import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
VENV = ROOT / "target" / "bench-venv"
METHODS = ["ssmg-lhp", "ssmg-lhp-norevisit", "ssmg-greedy", "semantic-greedy", "value-greedy"]
SETS = [("gen100", "generated houses and offices"), ("real100", "real layouts")]
MIN_N = 10


def ensure_matplotlib():
    try:
        import matplotlib  # noqa: F401

        return
    except ImportError:
        pass
    py = VENV / "bin" / "python"
    if not py.exists():
        subprocess.check_call([sys.executable, "-m", "venv", str(VENV)])
    subprocess.check_call([str(py), "-m", "pip", "install", "-q", "matplotlib"])
    os.execv(str(py), [str(py), *sys.argv])


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    ensure_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = pathlib.Path(sys.argv[1])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for row, (tag, title) in enumerate(SETS):
        for method in METHODS:
            path = results / f"{tag}_{method}.json"
            if not path.exists():
                continue
            r = json.loads(path.read_text())
            pts = [p for p in r["per_index"] if p["n"] >= MIN_N]
            xs = [p["index"] for p in pts]
            style = "-o" if method.startswith("ssmg-lhp") else "--s"
            for col, key in enumerate(["sr", "spl"]):
                axes[row][col].plot(xs, [p[key] for p in pts], style, label=method, markersize=4)
        for col, name in enumerate(["success rate", "SPL"]):
            ax = axes[row][col]
            ax.set_title(f"{name}, {title}")
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("subtask index in the episode")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"ssmg eval: success and SPL by subtask index (indices with n >= {MIN_N})")
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=110)
    print(f"wrote {sys.argv[2]}")


if __name__ == "__main__":
    main()
