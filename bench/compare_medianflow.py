#!/usr/bin/env python3
"""Our Median Flow against OpenCV's, under the same scripted user.

    python3 bench/compare_medianflow.py DIR [DIR ...]

For each sequence folder (img/ + groundtruth.txt, the contract's layout) this
runs OpenCV's `cv2.legacy.TrackerMedianFlow_create` under the contract's
scripted user (click on the first target frame; after a scored frame with
failure or IoU < 0.5, or a failure on a frame without the target, click on
the next target frame; clicks restart the tracker from the ground-truth box),
runs `clickbait-edge track --seq DIR --json` (release build), and prints both
trackers' figures side by side. Frame decoding is outside both timings.
With `--repeat N` each tracker replays every folder N times, the two
alternating, and the speed is each one's best run: on a shared machine a
single run's speed swings by up to 2x, which hides a 1.5x difference.
With `--restart-every N` both trackers are restarted from the ground truth
every N frames instead, and only then (`track --restart-every N`): they are
scored on the same frames at the same track ages, so their accuracy compares
without the fresh boxes the scripted user hands the one it restarts more.
With `--threads N` both trackers share each update over N threads (OpenCV's
`cv2.setNumThreads`, our `track --threads`); by default each uses its own
default, OpenCV all cores and ours up to four.

On first use it creates bench/.venv and installs opencv-contrib-python-headless
and numpy there, then re-runs itself inside it.
"""

import argparse
import json
import math
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from benchlib import ROOT, ensure_venv, iou, read_groundtruth

PACKAGES = ["opencv-contrib-python-headless", "numpy"]
FRAME_SUFFIXES = {".jpg", ".jpeg", ".png"}
LOST_BELOW_IOU = 0.5


def replay_opencv(seq, restart_every=None):
    """The scripted user over OpenCV's Median Flow; returns the contract's figures.
    With `restart_every` N, the restarts of `track --restart-every N` instead:
    on the first target frame N frames after the last one, and only then, with
    the target's frames after a failure scored 0."""
    import cv2

    frames = sorted(p for p in (seq / "img").iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
    truth = read_groundtruth(seq)
    if len(frames) != len(truth):
        sys.exit(f"{seq}: {len(truth)} ground-truth lines for {len(frames)} frames")
    tracker, clicks, scores, calls, spent = None, 0, [], 0, 0.0
    last_click = None
    for i, (path, box) in enumerate(zip(frames, truth)):
        if restart_every is None:
            due = tracker is None
        else:
            due = last_click is None or i >= last_click + restart_every
        if due and box is not None:
            image = cv2.imread(str(path))
            began = time.perf_counter()
            # Legacy trackers cannot be initialised twice: a click makes a new one.
            tracker = cv2.legacy.TrackerMedianFlow_create()
            tracker.init(image, tuple(float(v) for v in box))
            spent += time.perf_counter() - began
            calls += 1
            clicks += 1
            last_click = i
        elif tracker is not None:
            image = cv2.imread(str(path))
            began = time.perf_counter()
            ok, found = tracker.update(image)
            spent += time.perf_counter() - began
            calls += 1
            held = ok
            if box is not None:
                score = iou(found, box) if ok else 0.0
                scores.append(score)
                if restart_every is None:
                    held = ok and score >= LOST_BELOW_IOU
            if not held:
                tracker = None
        elif box is not None and last_click is not None:
            # Only fixed restarts wait with the target in view.
            scores.append(0.0)
    return {
        "frames": len(frames),
        "target_frames": sum(b is not None for b in truth),
        "scored_frames": len(scores),
        "clicks": clicks,
        "mean_iou": sum(scores) / len(scores) if scores else None,
        "success_050": sum(s >= LOST_BELOW_IOU for s in scores) / len(scores) if scores else None,
        "fps": calls / spent if spent > 0 else None,
    }


def replay_ours(binary, seq, extra):
    """`clickbait-edge track --seq DIR --json` and its one JSON object."""
    out = subprocess.run([str(binary), "track", "--seq", str(seq), "--json", *extra], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout)


def best_speed(seq, name, runs):
    """The first of identical replays, with the best speed of them all."""
    figures = [{k: v for k, v in r.items() if k != "fps"} for r in runs]
    if any(f != figures[0] for f in figures):
        sys.exit(f"{seq}: {name}'s replays differ in more than speed: {figures}")
    speeds = [r["fps"] for r in runs if r["fps"] is not None]
    return {**runs[0], "fps": max(speeds) if speeds else None}


def sign_test(wins, losses):
    """Two-sided exact sign test: the chance of a split at least this uneven
    between `wins` and `losses` (ties left out) if each side were as likely."""
    n = wins + losses
    if n == 0:
        return 1.0
    k = min(wins, losses)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def summary(results):
    """Lines comparing the two trackers over all folders: totals, IoU and
    success over every scored frame, and how many folders each does better
    on, with the sign test's p. One folder's clicks swing by one or two under
    any small change, so the totals and the split say more than any row."""
    pairs = list(results.values())
    lines = []
    for name in ("ours", "opencv"):
        rows = [p[name] for p in pairs]
        scored = sum(r["scored_frames"] for r in rows)

        def weighted(key):
            return sum((r[key] or 0.0) * r["scored_frames"] for r in rows) / scored if scored else None

        line = (f"all {len(pairs)} folders, {name:<7}: clicks {sum(r['clicks'] for r in rows)}, "
                f"mean IoU {cell(weighted('mean_iou'), 3)} and success@.5 {cell(weighted('success_050'), 3)} "
                f"over {scored} scored frames")
        ratios = [p["ours"]["fps"] / p["opencv"]["fps"] for p in pairs if p["ours"]["fps"] and p["opencv"]["fps"]]
        if name == "ours" and ratios:
            line += f", speed {min(ratios):.2f}-{max(ratios):.2f}x OpenCV's"
        lines.append(line)
    for key, label, fewer_is_better in (("clicks", "clicks", True), ("mean_iou", "mean IoU", False),
                                        ("success_050", "success@.5", False)):
        better = worse = 0
        for p in pairs:
            ours, theirs = p["ours"][key], p["opencv"][key]
            if ours is None or theirs is None or ours == theirs:
                continue
            if (ours < theirs) == fewer_is_better:
                better += 1
            else:
                worse += 1
        ties = len(pairs) - better - worse
        lines.append(f"{label:<10}: ours better on {better}, worse on {worse}, tied on {ties} "
                     f"(sign test p = {sign_test(better, worse):.3f})")
    return lines


def cell(value, digits):
    return "-" if value is None else f"{value:.{digits}f}"


def main():
    ensure_venv(PACKAGES, ["cv2", "numpy"])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("seqs", nargs="+", type=Path, help="sequence folders")
    parser.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "clickbait-edge",
                        help="the clickbait-edge binary (built with cargo --release unless --no-build)")
    parser.add_argument("--no-build", action="store_true", help="use --bin as it is")
    parser.add_argument("--ours-arg", action="append", default=[],
                        help="extra argument for `clickbait-edge track` (repeatable)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="replays per tracker and folder, alternating; fps is the best (default 1)")
    parser.add_argument("--threads", type=int,
                        help="threads per update for both trackers (default: each its own default)")
    parser.add_argument("--restart-every", type=int, metavar="N",
                        help="restart both trackers every N frames instead of after each loss "
                             "(`track --restart-every`): both are scored on the same frames")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if args.threads is not None and args.threads < 1:
        parser.error("--threads must be at least 1")
    if args.restart_every is not None and args.restart_every < 1:
        parser.error("--restart-every must be at least 1")
    if not args.no_build:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "clickbait-edge"], cwd=ROOT, check=True)

    import cv2

    ours_args = list(args.ours_arg)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
        ours_args += ["--threads", str(args.threads)]
    if args.restart_every is not None:
        ours_args += ["--restart-every", str(args.restart_every)]
    results = {}
    for seq in args.seqs:
        runs = {"ours": [], "opencv": []}
        for _ in range(args.repeat):
            runs["ours"].append(replay_ours(args.bin, seq, ours_args))
            runs["opencv"].append(replay_opencv(seq, args.restart_every))
        results[str(seq)] = {name: best_speed(seq, name, r) for name, r in runs.items()}
    if args.json:
        print(json.dumps(results))
        return
    # `seqs` is never empty; older binaries print no thread count.
    threads = next(iter(results.values()))["ours"].get("threads", "?")
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads; ours: {args.bin.name} {' '.join(ours_args)}, "
          f"{threads} threads; "
          f"fps: best of {args.repeat}")
    header = f"{'sequence':<28} {'frames':>6} {'targets':>7} {'tracker':<7} {'clicks':>6} {'scored':>6} " \
             f"{'meanIoU':>7} {'succ@.5':>7} {'fps':>7} {'speed':>6}"
    print(header)
    print("-" * len(header))
    names = Counter(Path(seq).name for seq in results)
    for seq, pair in results.items():
        base = pair["opencv"]["fps"]
        # Folders of several renders share names: tell them apart by parent.
        seq = Path(seq)
        label = seq.name if names[seq.name] == 1 else f"{seq.parent.name}/{seq.name}"
        for name, r in pair.items():
            ratio = r["fps"] / base if r["fps"] and base else None
            print(f"{label[-28:]:<28} {r['frames']:>6} {r['target_frames']:>7} {name:<7} {r['clicks']:>6} "
                  f"{r['scored_frames']:>6} {cell(r['mean_iou'], 3):>7} {cell(r['success_050'], 3):>7} "
                  f"{cell(r['fps'], 0):>7} {cell(ratio, 2):>5}x")
    if len(results) > 1:
        print()
        print("\n".join(summary(results)))


if __name__ == "__main__":
    main()
