"""Crops of the top-K 'other' false positives of a detections CSV on a phase: a montage."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from seqfiles import gt, boxes, iou
from PIL import Image, ImageDraw
D, det, out, K = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
G=gt(D+'/groundtruth.txt')
L=boxes(D+'/lookalikes.txt')
imgs=sorted(os.listdir(D+'/img'))
ds=[]
for l in open(det):
    if l.startswith('frame'): continue
    f,s,x,y,w,h=map(float,l.split(',')); ds.append((s,int(f)-1,(x,y,w,h)))
ds.sort(key=lambda t:-t[0])
picked=[]
for s,f,d in ds[:len([g for g in G if g])]:
    g=G[f]
    if g is not None and iou(d,g)>0.1: continue
    if any(iou(d,l)>=0.5 for l in L[f]): continue
    picked.append((s,f,d))
picked=picked[:K]
T=96; cols=8; rows=(len(picked)+cols-1)//cols
M=Image.new('RGB',(cols*T,rows*(T+12)),'white'); dr=ImageDraw.Draw(M)
for i,(s,f,d) in enumerate(picked):
    im=Image.open(D+'/img/'+imgs[f]).convert('RGB')
    x,y,w,h=d; m=max(w,h)*0.5
    c=im.crop((int(x-m),int(y-m),int(x+w+m),int(y+h+m))).resize((T,T))
    cd=ImageDraw.Draw(c); sx=T/(w+2*m); cd.rectangle([m*sx,m*sx,(m+w)*sx,(m+h)*sx],outline='yellow')
    M.paste(c,((i%cols)*T,(i//cols)*(T+12)))
    dr.text(((i%cols)*T+2,(i//cols)*(T+12)+T),'%d %.2f %dx%d'%(f+1,s,w,h),fill='black')
M.save(out); print(len(picked),'crops ->',out)
