"""The classic PASCAL VOC evaluation, as the reference for `clickbait-edge ap`.

usage: voc_eval.py SEQ_DIR DETECTIONS_CSV  -> prints {"ap", "positives", "detections"}

`voc_eval` and `voc_ap` are py-faster-rcnn's (lib/datasets/voc_eval.py, by
Bharath Hariharan) with `use_07_metric=True`, kept line for line where they
compute; only their input is adapted: the ground truth comes from a sequence
folder's groundtruth.txt (at most one target per frame, none difficult) and
the detections from our CSV, each box x,y,w,h turned into VOC's inclusive
corners x, y, x+w-1, y+h-1. One deliberate difference, as the project's
contract says: the 11 recall points are computed as k / 10, where the original
accumulates np.arange(0., 1.1, 0.1) (0.30000000000000004, ...), so that a
recall of exactly 0.3 reaches the 0.3 point.
"""

import csv
import json
import os
import re
import sys

import numpy as np


def corners(x, y, w, h):
    return [x, y, x + w - 1.0, y + h - 1.0]


def read_groundtruth(seq_dir):
    """One record list per frame: [] where the target is absent."""
    for name in ("groundtruth.txt", "groundtruth_rect.txt"):
        path = os.path.join(seq_dir, name)
        if os.path.isfile(path):
            break
    with open(path) as f:
        lines = f.read().rstrip().splitlines()
    recs = []
    for line in lines:
        v = [float(t) for t in re.split(r"[,\s]+", line.strip())]
        absent = all(np.isnan(v)) or v == [0.0, 0.0, 0.0, 0.0]
        recs.append([] if absent else [{"bbox": corners(*v), "difficult": 0}])
    return recs


def read_detections(csv_path):
    """(image_ids, confidence, BB) as voc_eval builds them from its detfile."""
    with open(csv_path) as f:
        rows = [r for r in csv.reader(f) if r and r[0].strip() != "frame"]
    image_ids = [int(r[0]) - 1 for r in rows]
    confidence = np.array([float(r[1]) for r in rows])
    BB = np.array([corners(*[float(z) for z in r[2:6]]) for r in rows]).reshape(-1, 4)
    return image_ids, confidence, BB


def voc_ap(rec, prec, use_07_metric=False):
    if use_07_metric:
        # 11 point metric
        ap = 0.0
        # Deliberate difference: k / 10 instead of np.arange(0., 1.1, 0.1).
        for t in [k / 10 for k in range(11)]:
            if np.sum(rec >= t) == 0:
                p = 0
            else:
                p = np.max(prec[rec >= t])
            ap = ap + p / 11.0
    else:
        raise NotImplementedError("only the VOC2007 11-point metric is used")
    return ap


def voc_eval(recs, image_ids, confidence, BB, ovthresh=0.5, use_07_metric=True):
    # extract gt objects for this class
    class_recs = {}
    npos = 0
    for imagename, R in enumerate(recs):
        bbox = np.array([x["bbox"] for x in R]).reshape(-1, 4)
        difficult = np.array([x["difficult"] for x in R]).astype(bool)
        det = [False] * len(R)
        npos = npos + sum(~difficult)
        class_recs[imagename] = {"bbox": bbox, "difficult": difficult, "det": det}

    # sort by confidence
    sorted_ind = np.argsort(-confidence)
    BB = BB[sorted_ind, :]
    image_ids = [image_ids[x] for x in sorted_ind]

    # go down dets and mark TPs and FPs
    nd = len(image_ids)
    tp = np.zeros(nd)
    fp = np.zeros(nd)
    for d in range(nd):
        R = class_recs[image_ids[d]]
        bb = BB[d, :].astype(float)
        ovmax = -np.inf
        BBGT = R["bbox"].astype(float)

        if BBGT.size > 0:
            # compute overlaps
            # intersection
            ixmin = np.maximum(BBGT[:, 0], bb[0])
            iymin = np.maximum(BBGT[:, 1], bb[1])
            ixmax = np.minimum(BBGT[:, 2], bb[2])
            iymax = np.minimum(BBGT[:, 3], bb[3])
            iw = np.maximum(ixmax - ixmin + 1.0, 0.0)
            ih = np.maximum(iymax - iymin + 1.0, 0.0)
            inters = iw * ih

            # union
            uni = (
                (bb[2] - bb[0] + 1.0) * (bb[3] - bb[1] + 1.0)
                + (BBGT[:, 2] - BBGT[:, 0] + 1.0) * (BBGT[:, 3] - BBGT[:, 1] + 1.0)
                - inters
            )

            overlaps = inters / uni
            ovmax = np.max(overlaps)
            jmax = np.argmax(overlaps)

        if ovmax > ovthresh:
            if not R["difficult"][jmax]:
                if not R["det"][jmax]:
                    tp[d] = 1.0
                    R["det"][jmax] = 1
                else:
                    fp[d] = 1.0
        else:
            fp[d] = 1.0

    # compute precision recall
    fp = np.cumsum(fp)
    tp = np.cumsum(tp)
    with np.errstate(invalid="ignore", divide="ignore"):  # npos == 0 gives NaN recalls, AP 0
        rec = tp / float(npos)
    # avoid divide by zero in case the first detection matches a difficult
    # ground truth
    prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    ap = voc_ap(rec, prec, use_07_metric)

    return rec, prec, ap, int(npos)


def main():
    seq_dir, csv_path = sys.argv[1:3]
    recs = read_groundtruth(seq_dir)
    image_ids, confidence, BB = read_detections(csv_path)
    _, _, ap, npos = voc_eval(recs, image_ids, confidence, BB)
    print(json.dumps({"ap": float(ap), "positives": npos, "detections": len(image_ids)}))


if __name__ == "__main__":
    main()
