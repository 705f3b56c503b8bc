#!/usr/bin/env python3
"""The box IoU a perfect segmenter reaches under the paper's post-processing.

For every target of each sequence folder (OTB layout: groundtruth.txt with
x,y,w,h per frame, scenario.json with the frame's width and height, or
--size WxH), the ground-truth box goes through the rule of Section III-B
(edge/src/segment/postprocess.rs): a box whose smaller side is under a tenth
of the frame's smaller dimension grows by 20 % on both sides about its
centre, then is clipped to the frame. Prints, per folder, the share of
targets the rule enlarges and the mean IoU of the ruled box with the truth:
the ceiling of `segment --seq`'s mean box IoU.

Usage: bench/segment_cap.py [--size WxH] DIR...   (standard library only)
"""
import argparse
import json
import math
import os

THIN_SHARE = 0.1
THIN_GROWTH = 1.2


def iou(a, b):
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    ix = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    iy = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    inter = ix * iy
    return inter / (aw * ah + bw * bh - inter)


def ruled(box, width, height):
    x, y, w, h = box
    if min(w, h) >= THIN_SHARE * min(width, height):
        return box
    cx, cy, w, h = x + w / 2, y + h / 2, w * THIN_GROWTH, h * THIN_GROWTH
    x0, y0 = max(0.0, cx - w / 2), max(0.0, cy - h / 2)
    x1, y1 = min(width, cx + w / 2), min(height, cy + h / 2)
    return (x0, y0, x1 - x0, y1 - y0)


def targets(folder):
    with open(os.path.join(folder, "groundtruth.txt")) as f:
        for line in f:
            values = [float(v) for v in line.replace(",", " ").split()]
            if len(values) == 4 and all(map(math.isfinite, values)) and values[2] > 0 and values[3] > 0:
                yield tuple(values)


def frame_size(folder, size):
    if size:
        width, height = size.lower().split("x")
        return int(width), int(height)
    with open(os.path.join(folder, "scenario.json")) as f:
        spec = json.load(f)
    return spec["width"], spec["height"]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", help="frame size WxH, for folders without scenario.json")
    parser.add_argument("dirs", nargs="+")
    args = parser.parse_args()
    print("| folder | targets | enlarged by the rule | perfect segmenter's mean box IoU |")
    print("|---|---|---|---|")
    for folder in args.dirs:
        width, height = frame_size(folder, args.size)
        boxes = list(targets(folder))
        if not boxes:
            raise SystemExit(f"{folder}: no target in groundtruth.txt")
        caps = [iou(ruled(b, width, height), b) for b in boxes]
        enlarged = sum(c < 1.0 for c in caps)
        print(f"| {folder} | {len(boxes)} | {enlarged / len(boxes):.0%} | {sum(caps) / len(caps):.3f} |")


if __name__ == "__main__":
    main()
