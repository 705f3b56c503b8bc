"""Sequence folders of symbolic links for session 35's diagnostics: a phase
replayed twice in time order (`x2`) or its frames in a shuffled order,
each `EPOCHS` times (`shufN`), ground truth reordered with them. The
frames are not copied.

    python3 folders.py SRC OUT x2|shufN [SEED]
"""

import os
import random
import sys

src, out, kind = sys.argv[1:4]
seed = int(sys.argv[4]) if len(sys.argv) > 4 else 7
frames = sorted(os.listdir(os.path.join(src, "img")))
truth = open(os.path.join(src, "groundtruth.txt")).read().splitlines()
assert len(truth) == len(frames), "one ground-truth line per frame"
if kind == "x2":
    order = list(range(len(frames))) * 2
elif kind.startswith("shuf"):
    order = [i for i in range(len(frames)) for _ in range(int(kind[4:]))]
    random.Random(seed).shuffle(order)
else:
    sys.exit(f"unknown kind {kind}")
os.makedirs(os.path.join(out, "img"))
with open(os.path.join(out, "groundtruth.txt"), "w") as f:
    for k, i in enumerate(order):
        os.symlink(os.path.abspath(os.path.join(src, "img", frames[i])), os.path.join(out, "img", f"{k + 1:06d}.jpg"))
        f.write(truth[i] + "\n")
