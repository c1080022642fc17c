#!/usr/bin/env python3
"""How far can validity changes be predicted from what the model sees at t? (docs/model.md)

Joint-level rows over a benchmark's episodes: for every frame t with a full observed window
(L = 10) of the test split and every third such frame of train and val, and every joint,
features available at t (the joint's validity over the window, frames since it was last valid,
its hand's valid-joint counts at t and t-1, how many frames in a row its hand has had no valid
joint, the hand's valid-joint count and the joint's validity at the hand's latest frame with a
valid joint, its last valid position in the camera of its frame, the hand's velocity, its pixel
position now and extrapolated k steps ahead, its distance to the image border, and 5 x 5 RGB
patches of the ego frame at t around both pixel positions). A gradient-boosted classifier (scikit-learn's HistGradientBoostingClassifier,
300 iterations) is fitted on train to predict the validity at t + k; its F1 is printed on val and
test at 0.5 and at the threshold that is best on val, next to "each joint keeps its validity at
t". With --oracle a second model also gets the ego frame at t + k sampled where the joint truly
is then (privileged: a bound on what image evidence could give).

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy safetensors scikit-learn pillow
    /tmp/venv/bin/python scripts/validity_probe.py DATA K [--oracle]

DATA is a benchmark directory (e.g. the demo's runs/demo/data), K the horizon step.
"""
import json, sys, numpy as np
from safetensors.numpy import load_file
from PIL import Image
from sklearn.ensemble import HistGradientBoostingClassifier
D=sys.argv[1]
man=json.load(open(D+'/manifest.json'))
K=int(sys.argv[2]) if len(sys.argv)>2 else 1
L=10
def patch(img,u,v,r=2):
    H,W,_=img.shape
    out=[]
    for dv in range(-r,r+1):
        for du in range(-r,r+1):
            x=int(np.clip(round(u)+du,0,W-1)); y=int(np.clip(round(v)+dv,0,H-1))
            out.extend(img[y,x,:3]/255.0)
    return out
def rows(split, oracle):
    X=[];Y=[];B=[]
    for ep in man['splits'][split]:
        e=f'{D}/episodes/{ep}'
        a=load_file(e+'/arrays.safetensors'); meta=json.load(open(e+'/episode.json'))
        I=meta['ego']['intrinsics']; fx,fy,cx,cy=I['fx'],I['fy'],I['cx'],I['cy']
        P=a['pose_mm']; V=a['pose_valid'].astype(np.float32); E=a['ego_extrinsics']
        N=P.shape[0]
        imgs={}
        def img(t):
            if t not in imgs: imgs[t]=np.asarray(Image.open(f'{e}/ego/{t:06d}.png').convert('RGB'),dtype=np.float32)
            return imgs[t]
        step=1 if split=='test' else 3
        for t in range(L-1,N-K,step):
            im=img(t)
            # last valid position per joint within window
            for j in range(42):
                h=0 if j<21 else 1
                hv=V[t,h*21:(h+1)*21]
                hist=V[t-L+1:t+1,j]
                # last valid position
                lv=None
                for s in range(t,t-L,-1):
                    if V[s,j]>0: lv=(s,P[s,j]);break
                if lv is None:
                    # use hand wrist/mean of valid joints at t
                    pts=P[t,h*21:(h+1)*21][hv>0]
                    p=pts.mean(0) if len(pts) else np.zeros(3); age=L
                else:
                    p=lv[1]; age=t-lv[0]
                # velocity from hand mean
                m1=P[t,h*21:(h+1)*21][hv>0]; m0=P[t-1,h*21:(h+1)*21][V[t-1,h*21:(h+1)*21]>0]
                vel=(m1.mean(0)-m0.mean(0)) if len(m1) and len(m0) else np.zeros(3)
                z=max(p[2],1.0); u=fx*p[0]/z+cx; v=fy*p[1]/z+cy
                pe=p+vel*K; ze=max(pe[2],1.0); ue=fx*pe[0]/ze+cx; ve=fy*pe[1]/ze+cy
                f=[V[t,j],hist.sum(),hist[-2],hist[-3],age,hv.sum(),V[t-1,h*21:(h+1)*21].sum(),j%21,h,*p,*vel,u,v,ue,ve,
                   min(u,64-u,v,64-v)]
                cnt=V[:,h*21:(h+1)*21].sum(1)
                n=0
                while n<L and cnt[t-n]==0: n+=1
                before=cnt[t-n] if n<L else -1
                vb=V[t-n,j] if n<L else -1
                f+=[n,before,vb]
                f+=patch(im,u,v)+patch(im,ue,ve)
                if oracle:
                    pf=P[t+K,j] if V[t+K,j]>0 else pe
                    # oracle: true future position (camera of t+K) when valid, and the image at t+K there
                    imf=img(t+K); zf=max(pf[2],1.0)
                    uf=fx*pf[0]/zf+cx; vf=fy*pf[1]/zf+cy
                    f+=patch(imf,uf,vf)
                X.append(f);Y.append(V[t+K,j]);B.append(V[t,j])
    return np.array(X,np.float32),np.array(Y),np.array(B)
def f1(y,p):
    tp=((y==1)&(p==1)).sum(); fp=((y==0)&(p==1)).sum(); fn=((y==1)&(p==0)).sum()
    return 2*tp/(2*tp+fp+fn)
for oracle in [False]+([True] if '--oracle' in sys.argv else []):
    Xtr,Ytr,Btr=rows('train',oracle); Xva,Yva,Bva=rows('val',oracle); Xte,Yte,Bte=rows('test',oracle)
    clf=HistGradientBoostingClassifier(max_iter=300,learning_rate=0.05,max_leaf_nodes=31,random_state=0).fit(Xtr,Ytr)
    pva=clf.predict_proba(Xva)[:,1]; pte=clf.predict_proba(Xte)[:,1]
    best=max(np.linspace(0.2,0.8,61),key=lambda th:f1(Yva,(pva>th).astype(int)))
    print(f'K={K} oracle={oracle} rows train {len(Ytr)} test {len(Yte)} change rate test {(Yte!=Bte).mean():.3f}')
    print(f'  val: baseline {f1(Yva,Bva):.4f}  model@0.5 {f1(Yva,(pva>0.5).astype(int)):.4f}  model@{best:.2f} {f1(Yva,(pva>best).astype(int)):.4f}')
    print(f'  test: baseline {f1(Yte,Bte):.4f}  model@0.5 {f1(Yte,(pte>0.5).astype(int)):.4f}  model@val-th {f1(Yte,(pte>best).astype(int)):.4f}  flips {( (pte>0.5).astype(int)!=Bte).sum()}')
