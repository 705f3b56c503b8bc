"""Readers shared by the evidence scripts under docs/toot/: a sequence folder's ground truth and look-alike boxes,
and the overlap of two (x, y, w, h) boxes."""
def gt(path):
    """groundtruth.txt: one (x, y, w, h) or None (NaN) per frame; comma or tab separated."""
    r = []
    for l in open(path):
        v = l.strip().replace('\t', ',').split(',')
        r.append(None if v[0].lower() == 'nan' else tuple(map(float, v)))
    return r
def boxes(path):
    """lookalikes.txt: per frame a list of (x, y, w, h), boxes separated by ';'."""
    return [[tuple(map(float, b.split(','))) for b in l.strip().split(';')] if l.strip() else [] for l in open(path)]
def iou(a, b):
    """Intersection over union of two (x, y, w, h) boxes."""
    iw = max(0, min(a[0]+a[2], b[0]+b[2]) - max(a[0], b[0])); ih = max(0, min(a[1]+a[3], b[1]+b[3]) - max(a[1], b[1]))
    i = iw*ih
    return i / (a[2]*a[3] + b[2]*b[3] - i)
