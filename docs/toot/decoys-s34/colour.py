"""Hue (degrees on YIQ's chroma plane) and chroma of the most saturated quarter of a box's pixels: the car-chaser
target in train and test frames, and the top false positives of a detections CSV on the test phase.
Usage (from a folder with the seed-1 renders under data/): colour.py DET.csv   (Pillow)"""
import sys, os, math
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from seqfiles import gt, boxes, iou
from PIL import Image
def yiq(r, g, b):
    i = 0.596*r - 0.274*g - 0.322*b; q = 0.211*r - 0.523*g + 0.312*b
    return math.degrees(math.atan2(q, i)), math.hypot(i, q)
def stats(D, frame, box):
    im = Image.open(D + '/img/' + sorted(os.listdir(D + '/img'))[frame]).convert('RGB')
    x, y, w, h = box
    px = sorted(im.crop((int(x), int(y), int(x+w), int(y+h))).get_flattened_data(), key=lambda p: -yiq(*p)[1])
    top = px[:max(1, len(px)//4)]
    rgb = [sum(p[c] for p in top)/len(top) for c in range(3)]
    return [round(v) for v in rgb], round(yiq(*rgb)[0], 1), round(yiq(*rgb)[1], 1)
for D, frames in (('data/car-chaser-train', [1, 55, 145, 505, 703, 793]), ('data/car-chaser-test', [139, 151, 169, 181, 193])):
    G = gt(D + '/groundtruth.txt')
    for f in frames: print('target', D, f, stats(D, f-1, G[f-1]))
dets = [l.strip().split(',') for l in open(sys.argv[1]) if not l.startswith('frame')]
G = gt('data/car-chaser-test/groundtruth.txt')
for f in (154, 162, 187, 200, 203, 315):
    ds = [tuple(map(float, d[2:])) for d in dets if int(d[0]) == f and float(d[1]) > 0.3]
    ds = [d for d in ds if G[f-1] is None or iou(d, G[f-1]) < 0.1]
    if ds: print('false positive', f, stats('data/car-chaser-test', f-1, ds[0]))
