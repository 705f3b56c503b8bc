import sys, collections
import os; sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from seqfiles import gt, boxes, iou
D='data/car-chaser-test'
G=gt(D+'/groundtruth.txt'); L=boxes(D+'/lookalikes.txt')
for tag in sys.argv[1:]:
    dets=collections.defaultdict(list)
    for l in open(f'trunc/det-{tag}.csv'):
        if l.startswith('frame'): continue
        f,s,x,y,w,h=map(float,l.split(',')); dets[int(f)-1].append((s,(x,y,w,h)))
    buckets=collections.defaultdict(lambda:[0,0,0.0,0.0,0])
    for i,g in enumerate(G):
        if g is None: continue
        size=max(g[2],g[3]); b='<16' if size<16 else '<24' if size<24 else '<40' if size<40 else '>=40'
        ts=max([s for s,d in dets[i] if iou(d,g)>0.5],default=0)
        ls=max([s for s,d in dets[i] if iou(d,g)<=0.5 and any(iou(d,l)>0.5 for l in L[i])],default=0)
        os_=max([s for s,d in dets[i] if iou(d,g)<=0.5 and not any(iou(d,l)>0.5 for l in L[i])],default=0)
        B=buckets[b]; B[0]+=1; B[1]+= ts>max(ls,os_); B[2]+=ts; B[3]+=ls; B[4]+= ls>ts
    print(tag, {k:(v[0], 'tgt-top %d'%v[1], 'tgt %.2f'%(v[2]/v[0]), 'look %.2f'%(v[3]/v[0]), 'look>tgt %d'%v[4]) for k,v in sorted(buckets.items())})
