"""Per-run P_max, and the mean run's, of every benchmark under a `toot-compare --out OUT` folder.

    python3 scripts/p_max_per_run.py OUT

Reads OUT/SCENARIO/STRATEGY/rounds.csv (columns run,round,frame,u,trained,p) and prints one line per
benchmark: P_0 (the mean over runs), the peak of the curve averaged frame by frame over the runs (the
table's P_max), and each run's own peak. Needs only the standard library.
"""

import csv
import sys
from collections import defaultdict
from pathlib import Path


def evaluations(rounds_csv):
    """{run: {train frame: AP}} over the evaluated rows."""
    runs = defaultdict(dict)
    with open(rounds_csv, newline="") as f:
        for row in csv.DictReader(f):
            if row["p"]:
                runs[row["run"]][int(row["frame"])] = float(row["p"])
    return runs


def main(out):
    for rounds_csv in sorted(Path(out).glob("*/*/rounds.csv")):
        runs = evaluations(rounds_csv)
        if not runs:
            continue
        # The mean run is defined on the frames every run evaluated.
        frames = set.intersection(*(set(r) for r in runs.values()))
        mean_run = max(sum(r[f] for r in runs.values()) / len(runs) for f in frames)
        p0 = sum(r[0] for r in runs.values()) / len(runs)
        peaks = " / ".join(f"{max(runs[k].values()):.3f}" for k in sorted(runs, key=int))
        scenario, strategy = rounds_csv.parent.parent.name, rounds_csv.parent.name
        print(f"{scenario:14s} {strategy:16s} P_0 {p0:.3f} mean-run P_max {mean_run:.3f} per run {peaks}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
