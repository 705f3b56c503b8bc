"""AP on the test phase against training rounds, one line per rounds.csv
that `toot` or `toot-compare` wrote, to compare runs side by side.

    python3 scripts/ap_curves.py OUT.png TITLE [target=AP] LABEL=ROUNDS.CSV ... [-- TITLE ...]

Each `--` starts another panel; `target=AP` draws the issue's target
(P_0 plus the lift asked) as a dashed line. Needs matplotlib.
"""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def curve(path):
    rounds, ap = [], []
    with open(path) as f:
        for row in csv.DictReader(f):
            if row["p"]:
                rounds.append(int(row["round"]))
                ap.append(float(row["p"]))
    return rounds, ap


out, panels = sys.argv[1], []
for arg in sys.argv[2:]:
    if arg == "--" or not panels:
        panels.append([])
    if arg != "--":
        panels[-1].append(arg)
fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.2), squeeze=False)
# One colour per label across the panels, so that a run keeps its colour.
colours = {}
for ax, (title, *lines) in zip(axes[0], panels):
    for line in lines:
        label, path = line.split("=", 1)
        if label == "target":
            ax.axhline(float(path), color="grey", linestyle="--", label=f"P_0 + the lift asked ({path})")
            continue
        colour = colours.setdefault(label, f"C{len(colours)}")
        ax.plot(*curve(path), marker="o", markersize=3, label=label, color=colour)
    ax.set(title=title, xlabel="training rounds", ylabel="AP on the test phase", ylim=(0, 0.8))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=110)
