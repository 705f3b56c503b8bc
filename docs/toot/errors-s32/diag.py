"""Car-chaser test errors of a detections CSV, by target size: how often the target is found, ranked first in its frame,
and what outranks it (look-alikes, other boxes by size). Usage: diag.py DET.csv [DET.csv...]"""
import sys, collections
import os; sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from seqfiles import gt, boxes, iou
D='data/car-chaser-test'
G=gt(D+'/groundtruth.txt'); L=boxes(D+'/lookalikes.txt')
def bucket(g):
    s=min(g[2],g[3]); return '<10' if s<10 else '10-15' if s<15 else '15-25' if s<25 else '25-40' if s<40 else '>=40'
ORDER=['<10','10-15','15-25','25-40','>=40']
for path in sys.argv[1:]:
    dets=collections.defaultdict(list); alld=[]
    for l in open(path):
        if l.startswith('frame'): continue
        f,s,x,y,w,h=map(float,l.split(',')); dets[int(f)-1].append((s,(x,y,w,h))); alld.append((s,int(f)-1,(x,y,w,h)))
    B=collections.defaultdict(lambda: collections.Counter())
    for i,g in enumerate(G):
        if g is None: continue
        b=bucket(g); C=B[b]; C['frames']+=1
        ts=max([s for s,d in dets[i] if iou(d,g)>=0.5],default=0)
        C['found@0.1']+= ts>=0.1; C['found@0.3']+= ts>=0.3
        others=[(s,d) for s,d in dets[i] if iou(d,g)<0.5]
        top=max(others,default=(0,None))
        if ts>top[0]: C['top']+=1
        elif top[1] is not None:
            d=top[1]
            if any(iou(d,l)>=0.5 for l in L[i]): C['beaten:lookalike']+=1
            elif iou(d,g)>0.1: C['beaten:part-of-target']+=1
            else: C['beaten:other']+=1
        C['tscore_sum']+=ts
    print(path)
    print('  %-7s %6s %9s %9s %5s %9s %8s %7s %7s'%('short','frames','found.1','found.3','top','beaten:L','beaten:P','beaten:O','mean_ts'))
    for b in ORDER:
        C=B[b]
        if not C['frames']: continue
        print('  %-7s %6d %9d %9d %5d %9d %8d %7d %7.3f'%(b,C['frames'],C['found@0.1'],C['found@0.3'],C['top'],C['beaten:lookalike'],C['beaten:part-of-target'],C['beaten:other'],C['tscore_sum']/C['frames']))
    # global ranking: of the top-231 detections, which are true / on target parts / look-alikes / other (by size)
    alld.sort(key=lambda t:-t[0]); used=set(); cnt=collections.Counter(); sizes=collections.Counter()
    for s,f,d in alld[:231]:
        g=G[f]
        if g is not None and iou(d,g)>=0.5 and f not in used: used.add(f); cnt['true']+=1; continue
        if g is not None and iou(d,g)>=0.5: cnt['duplicate']+=1; continue
        if g is not None and iou(d,g)>0.1: cnt['part']+=1; continue
        if any(iou(d,l)>=0.5 for l in L[f]): cnt['lookalike']+=1; continue
        cnt['other']+=1; sm=min(d[2],d[3]); sizes['<15' if sm<15 else '<40' if sm<40 else '>=40']+=1
        if g is None: cnt['other-on-absent-frame']+=1
    print('  top 231:', dict(cnt), 'other by short side:', dict(sizes))
