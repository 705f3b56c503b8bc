#!/usr/bin/env python3
"""Our click segmenter against OpenCV's GrabCut, from the same clicks.

    python3 bench/compare_grabcut.py [DIR ...] [--list FILE] [--every N] [--edge PATH] [--weights FILE]

For each sequence folder (img/ + groundtruth.txt, the contract's layout) and
each target frame, a click at the ground-truth box centre is turned into a box
two ways, both scored by IoU with the ground truth:

- ours: `clickbait-edge segment --seq DIR --json` (release build);
- GrabCut: `cv2.grabCut` started from a square window around the click, as
  large as the first window our segmenter looks at (a sixth of the frame's
  smaller side, at least 96 px), everything outside it background and a disc
  of radius 3 at the click sure foreground, 5 iterations, run on a region of
  twice the window's side for speed. Its mask then goes through the paper's
  post-processing exactly as ours does (8-connected region with the click or
  else the closest one, its box, a 20x20 box when empty, both sides +20 % when
  the smaller side is under a tenth of the frame's smaller dimension, clipped).

Prints, per folder, the target's size (median and range of its box's longer
side), both methods' mean tight-box IoU (the region's box, or the fallback,
before the +20 % rule: `mean_tight_iou`), their mean training-box IoU and ms
per click, then the mean over folders. `--list FILE` adds the folders listed
in FILE (one a line, as data/real/eval.txt from scripts/real-data);
`--every N` clicks on every Nth target frame only, the same frames for both.
Frame decoding is outside both timings.

On first use it creates bench/.venv and installs opencv-contrib-python-headless
and numpy there, then re-runs itself inside it.
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchlib import ROOT, ensure_venv, iou, read_groundtruth

PACKAGES = ["opencv-contrib-python-headless", "numpy"]
FRAME_SUFFIXES = {".jpg", ".jpeg", ".png"}
FALLBACK_SIDE = 20.0
THIN_SHARE = 0.1
THIN_GROWTH = 1.2
MIN_WINDOW = 96
ITERATIONS = 5


def square_around(click, side, width, height):
    """The side x side square centred on the click, moved inside the frame (as ours)."""

    def place(c, n):
        length = max(1, min(side, n))
        start = int(min(max(round(c - length / 2), 0), n - length))
        return start, length

    (x, w), (y, h) = place(click[0], width), place(click[1], height)
    return x, y, w, h


def region_box(mask, click):
    """The paper's region selection on a binary mask: the box (x, y, w, h) of the
    8-connected region holding the click, or of the closest one; None when empty."""
    import cv2
    import numpy as np

    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        return None
    cx, cy = int(math.floor(click[0])), int(math.floor(click[1]))
    h, w = mask.shape
    label = labels[cy, cx] if 0 <= cx < w and 0 <= cy < h else 0
    if label == 0:
        ys, xs = np.nonzero(labels)
        d = (xs + 0.5 - click[0]) ** 2 + (ys + 0.5 - click[1]) ** 2
        # Row-major first on ties, as ours.
        label = labels[ys[np.argmin(d)], xs[np.argmin(d)]]
    ys, xs = np.nonzero(labels == label)
    return float(xs.min()), float(ys.min()), float(xs.max() + 1 - xs.min()), float(ys.max() + 1 - ys.min())


def finish_box(region, click, width, height, grow=True):
    """Fallback box, thin-box enlargement (unless `grow` is false: the tight
    box), clip: the paper's last steps."""
    x, y, w, h = region or (click[0] - FALLBACK_SIDE / 2, click[1] - FALLBACK_SIDE / 2, FALLBACK_SIDE, FALLBACK_SIDE)
    if grow and min(w, h) < THIN_SHARE * min(width, height):
        cx, cy = x + w / 2, y + h / 2
        w, h = w * THIN_GROWTH, h * THIN_GROWTH
        x, y = cx - w / 2, cy - h / 2
    x0, y0 = max(x, 0.0), max(y, 0.0)
    x1, y1 = min(x + w, float(width)), min(y + h, float(height))
    return x0, y0, max(x1 - x0, 1.0), max(y1 - y0, 1.0)


def grabcut_box(image, click):
    """GrabCut from one click; returns the post-processed box and the tight box."""
    import cv2
    import numpy as np

    height, width = image.shape[:2]
    side = max(MIN_WINDOW, min(width, height) // 6)
    wx, wy, ww, wh = square_around(click, side, width, height)
    rx, ry, rw, rh = square_around(click, 2 * side, width, height)
    roi = image[ry : ry + rh, rx : rx + rw]
    mask = np.full((rh, rw), cv2.GC_BGD, np.uint8)
    mask[wy - ry : wy - ry + wh, wx - rx : wx - rx + ww] = cv2.GC_PR_FGD
    cv2.circle(mask, (int(click[0]) - rx, int(click[1]) - ry), 3, cv2.GC_FGD, -1)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(roi, mask, None, bgd, fgd, ITERATIONS, cv2.GC_INIT_WITH_MASK)
    full = np.zeros((height, width), bool)
    full[ry : ry + rh, rx : rx + rw] = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
    region = region_box(full, click)
    return finish_box(region, click, width, height), finish_box(region, click, width, height, grow=False)


def score_grabcut(seq, every):
    """GrabCut over every `every`th target frame; the contract's segment figures."""
    import cv2

    frames = sorted(p for p in (seq / "img").iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
    truth = read_groundtruth(seq)
    if len(frames) != len(truth):
        sys.exit(f"{seq}: {len(truth)} ground-truth lines for {len(frames)} frames")
    ious, tight_ious, ms = [], [], []
    targets = [(path, box) for path, box in zip(frames, truth) if box is not None]
    for path, box in targets[::every]:
        image = cv2.imread(str(path))
        h, w = image.shape[:2]
        click = (min(max(box[0] + box[2] / 2, 0.0), w - 1e-6), min(max(box[1] + box[3] / 2, 0.0), h - 1e-6))
        start = time.perf_counter()
        got, tight = grabcut_box(image, click)
        ms.append((time.perf_counter() - start) * 1e3)
        ious.append(iou(got, box))
        tight_ious.append(iou(tight, box))
    if not ious:
        sys.exit(f"{seq}: no frame has the target")
    return {
        "frames": len(ious),
        "mean_box_iou": statistics.fmean(ious),
        "median_box_iou": statistics.median(ious),
        "mean_tight_iou": statistics.fmean(tight_ious),
        "ms_per_click": statistics.fmean(ms),
    }


def target_size(seq, every):
    """Median, smallest and largest longer side of the clicked frames' boxes."""
    sides = [max(b[2], b[3]) for b in [b for b in read_groundtruth(seq) if b is not None][::every]]
    return statistics.median(sides), min(sides), max(sides)


def score_ours(seq, edge, weights, every):
    """`clickbait-edge segment --seq DIR --every N --json`."""
    command = [str(edge), "segment", "--seq", str(seq), "--every", str(every), "--json"]
    if weights:
        command += ["--weights", str(weights)]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main():
    ensure_venv(PACKAGES, ["cv2", "numpy"])
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="*", type=Path, help="sequence folders")
    parser.add_argument("--list", type=Path, help="a file listing more folders, one a line")
    parser.add_argument("--every", type=int, default=1, help="click on every Nth target frame")
    parser.add_argument("--edge", type=Path, default=ROOT / "target" / "release" / "clickbait-edge")
    parser.add_argument("--weights", type=Path, help="segmenter weights (default: the shipped ones)")
    args = parser.parse_args()
    if not args.edge.exists():
        sys.exit(f"{args.edge} not found: cargo build --release -p clickbait-edge")
    dirs = list(args.dirs)
    if args.list:
        dirs += [Path(line.strip()) for line in args.list.read_text().splitlines() if line.strip()]
    if not dirs:
        sys.exit("give sequence folders or --list FILE")
    header = (
        f"{'folder':<22} {'clicks':>6} {'target px':>14} {'tight IoU ours':>14} {'GrabCut':>8}"
        f" {'box IoU ours':>12} {'GrabCut':>8} {'ms ours':>8} {'GrabCut':>8}"
    )
    print(header)
    print("-" * len(header))
    rows = []
    for seq in dirs:
        ours, grabcut = score_ours(seq, args.edge, args.weights, args.every), score_grabcut(seq, args.every)
        median, low, high = target_size(seq, args.every)
        rows.append((ours, grabcut))
        print(
            f"{seq.name:<22} {ours['frames']:>6} {f'{median:.0f} ({low:.0f}-{high:.0f})':>14}"
            f" {ours['mean_tight_iou']:>14.3f} {grabcut['mean_tight_iou']:>8.3f}"
            f" {ours['mean_box_iou']:>12.3f} {grabcut['mean_box_iou']:>8.3f}"
            f" {ours['ms_per_click']:>8.1f} {grabcut['ms_per_click']:>8.1f}"
        )
    if len(rows) > 1:
        mean = lambda i, key: statistics.fmean(r[i][key] for r in rows)  # noqa: E731
        print("-" * len(header))
        print(
            f"{'mean of folders':<22} {sum(r[0]['frames'] for r in rows):>6} {'':>14}"
            f" {mean(0, 'mean_tight_iou'):>14.3f} {mean(1, 'mean_tight_iou'):>8.3f}"
            f" {mean(0, 'mean_box_iou'):>12.3f} {mean(1, 'mean_box_iou'):>8.3f}"
            f" {mean(0, 'ms_per_click'):>8.1f} {mean(1, 'ms_per_click'):>8.1f}"
        )
        below = [seq.name for seq, (o, g) in zip(dirs, rows) if o["mean_tight_iou"] <= g["mean_tight_iou"]]
        print(f"ours not above GrabCut (tight IoU): {', '.join(below) or 'none'}")


if __name__ == "__main__":
    main()
