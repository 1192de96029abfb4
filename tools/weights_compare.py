#!/usr/bin/env python3
"""Relative L2 and largest absolute difference between two safetensors files of
float32 weights (two trainings of one seed under different CPU code paths).

Usage: tools/weights_compare.py A.safetensors B.safetensors"""
import json, struct, sys
import numpy as np
def load(p):
    b=open(p,'rb').read(); n=struct.unpack('<Q',b[:8])[0]; h=json.loads(b[8:8+n]); d=b[8+n:]
    out={}
    for k,v in h.items():
        if k=='__metadata__': continue
        if v['dtype'] != 'F32':
            sys.exit(f"{p}: tensor {k} is {v['dtype']}, not F32")
        s,e=v['data_offsets']; out[k]=np.frombuffer(d[s:e],dtype=np.float32)
    return out
a=load(sys.argv[1]); b=load(sys.argv[2])
num=sum(((a[k]-b[k]).astype(np.float64)**2).sum() for k in a); den=sum((a[k].astype(np.float64)**2).sum() for k in a)
mx=max(np.abs(a[k]-b[k]).max() for k in a)
print('rel L2 %.2e  max abs %.2e  tensors %d'%((num/den)**0.5, mx, len(a)))
