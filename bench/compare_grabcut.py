#!/usr/bin/env python3
"""Our click segmenter against OpenCV's GrabCut, from the same clicks.

    python3 bench/compare_grabcut.py DIR [DIR ...] [--edge PATH] [--weights FILE]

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

Prints both methods' mean / median box IoU and ms per click side by side.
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


def finish_box(region, click, width, height):
    """Fallback box, thin-box enlargement, clip: the paper's last steps."""
    x, y, w, h = region or (click[0] - FALLBACK_SIDE / 2, click[1] - FALLBACK_SIDE / 2, FALLBACK_SIDE, FALLBACK_SIDE)
    if min(w, h) < THIN_SHARE * min(width, height):
        cx, cy = x + w / 2, y + h / 2
        w, h = w * THIN_GROWTH, h * THIN_GROWTH
        x, y = cx - w / 2, cy - h / 2
    x0, y0 = max(x, 0.0), max(y, 0.0)
    x1, y1 = min(x + w, float(width)), min(y + h, float(height))
    return x0, y0, max(x1 - x0, 1.0), max(y1 - y0, 1.0)


def grabcut_box(image, click):
    """GrabCut from one click; returns the post-processed box."""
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
    return finish_box(region_box(full, click), click, width, height)


def score_grabcut(seq):
    """GrabCut over every target frame; the contract's segment figures."""
    import cv2

    frames = sorted(p for p in (seq / "img").iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
    truth = read_groundtruth(seq)
    if len(frames) != len(truth):
        sys.exit(f"{seq}: {len(truth)} ground-truth lines for {len(frames)} frames")
    ious, ms = [], []
    for path, box in zip(frames, truth):
        if box is None:
            continue
        image = cv2.imread(str(path))
        h, w = image.shape[:2]
        click = (min(max(box[0] + box[2] / 2, 0.0), w - 1e-6), min(max(box[1] + box[3] / 2, 0.0), h - 1e-6))
        start = time.perf_counter()
        got = grabcut_box(image, click)
        ms.append((time.perf_counter() - start) * 1e3)
        ious.append(iou(got, box))
    if not ious:
        sys.exit(f"{seq}: no frame has the target")
    return {
        "frames": len(ious),
        "mean_box_iou": statistics.fmean(ious),
        "median_box_iou": statistics.median(ious),
        "ms_per_click": statistics.fmean(ms),
    }


def score_ours(seq, edge, weights):
    """`clickbait-edge segment --seq DIR --json`."""
    command = [str(edge), "segment", "--seq", str(seq), "--json"]
    if weights:
        command += ["--weights", str(weights)]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main():
    ensure_venv(PACKAGES, ["cv2", "numpy"])
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="+", type=Path, help="sequence folders")
    parser.add_argument("--edge", type=Path, default=ROOT / "target" / "release" / "clickbait-edge")
    parser.add_argument("--weights", type=Path, help="segmenter weights (default: the shipped ones)")
    args = parser.parse_args()
    if not args.edge.exists():
        sys.exit(f"{args.edge} not found: cargo build --release -p clickbait-edge")
    header = f"{'folder':<28} {'method':<8} {'frames':>6} {'mean IoU':>9} {'median IoU':>11} {'ms/click':>9}"
    print(header)
    print("-" * len(header))
    for seq in args.dirs:
        for name, result in (("ours", score_ours(seq, args.edge, args.weights)), ("grabcut", score_grabcut(seq))):
            print(
                f"{seq.name:<28} {name:<8} {result['frames']:>6} {result['mean_box_iou']:>9.3f}"
                f" {result['median_box_iou']:>11.3f} {result['ms_per_click']:>9.1f}"
            )


if __name__ == "__main__":
    main()
