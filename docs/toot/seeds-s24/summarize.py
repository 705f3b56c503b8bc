#!/usr/bin/env python3
"""The table and plot of sweep.sh's runs: P_0, P_max and the lift per render
seed, against the share of test targets a default box fits.

    python3 summarize.py SWEEP_DIR [PLOT.png]   (the plot needs matplotlib)
"""

import json
import statistics
import sys
from pathlib import Path


def load(sweep, label):
    """{seed: figures} of the runs labelled `label`."""
    runs = {}
    for path in sweep.glob(f"{label}-s*.json"):
        seed = int(path.stem.rsplit("-s", 1)[1])
        text = path.read_text()
        if not text.strip():  # a run still going
            continue
        figures = json.loads(text)
        figures["lift"] = figures["p_max"] - figures["p0"]
        runs[seed] = figures
    return dict(sorted(runs.items()))


def main():
    sweep = Path(sys.argv[1])
    sets = {
        "person-finder": load(sweep, "pf"),
        "person-finder, --replay 200 --average 0.98": load(sweep, "pfra"),
        "car-chaser": load(sweep, "cc"),
    }
    print("| scenario | seed | test coverage | P_0 | P_max | lift |")
    print("|---|---|---|---|---|---|")
    for name, runs in sets.items():
        for seed, f in runs.items():
            print(f"| {name} | {seed} | {f['test_coverage']:.3f} | {f['p0']:.3f} | {f['p_max']:.3f} | {f['lift']:.3f} |")
    print()
    for name, runs in sets.items():
        if runs:
            lifts = [f["lift"] for f in runs.values()]
            print(f"{name}: {len(lifts)} seeds, lift median {statistics.median(lifts):.3f}, "
                  f"mean {statistics.mean(lifts):.3f}, range {min(lifts):.3f}-{max(lifts):.3f}")
    if len(sys.argv) > 2:
        plot(sets, sys.argv[2])


def plot(sets, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for (name, runs), marker in zip(sets.items(), "oxs"):
        xs = [f["test_coverage"] for f in runs.values()]
        ys = [f["lift"] for f in runs.values()]
        ax.scatter(xs, ys, marker=marker, label=name)
        for seed, f in runs.items():
            ax.annotate(str(seed), (f["test_coverage"], f["lift"]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
    ax.axhline(0.25, color="grey", linestyle="--", linewidth=0.8)
    ax.axhline(0.30, color="grey", linestyle=":", linewidth=0.8)
    ax.set_xlabel("test targets a default box fits (inspect: prior_coverage)")
    ax.set_ylabel("P_max(bbox) - P_0, one run")
    ax.set_title("Learning by render seed (labels: seed; lines: the issue's 0.25 and 0.30)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
