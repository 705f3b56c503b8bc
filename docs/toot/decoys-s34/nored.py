"""Drops every detection on a red-hued box (hue over 12 degrees on YIQ's chroma plane, chroma over 40) that does not
overlap the target, scored above 0.15: the AP of a detector that never fires on the test phase's red cars.
Usage: nored.py DET.csv OUT.csv, then clickbait-edge ap --detections OUT.csv --seq data/car-chaser-test --json  (Pillow)"""
import sys, os, math
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from seqfiles import gt, boxes, iou
from PIL import Image
D='data/car-chaser-test'; imgs=sorted(os.listdir(D+'/img'))
G=gt(D+'/groundtruth.txt')
cache={}
def hue(f,box):
    if f not in cache: cache[f]=Image.open(D+'/img/'+imgs[f]).convert('RGB')
    x,y,w,h=box; px=list(cache[f].crop((int(x),int(y),int(x+w),int(y+h))).get_flattened_data())
    a=[]
    for r,g,b in px:
        i=0.596*r-0.274*g-0.322*b; q=0.211*r-0.523*g+0.312*b; a.append((math.hypot(i,q),r,g,b))
    a.sort(reverse=True); t=a[:max(1,len(a)//4)]
    r,g,b=[sum(p[c] for p in t)/len(t) for c in (1,2,3)]
    i=0.596*r-0.274*g-0.322*b; q=0.211*r-0.523*g+0.312*b
    return math.degrees(math.atan2(q,i)), math.hypot(i,q)
out=open(sys.argv[2],'w'); n=0
for l in open(sys.argv[1]):
    if l.startswith('frame'): out.write(l); continue
    v=l.strip().split(','); f=int(v[0])-1; s=float(v[1]); d=tuple(map(float,v[2:]))
    if s>0.15 and (G[f] is None or iou(d,G[f])<0.1):
        hh,c=hue(f,d)
        if hh>12 and c>40: n+=1; continue
    out.write(l)
print('dropped',n)
