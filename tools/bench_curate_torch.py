#!/usr/bin/env python3
"""Reference for `demo-score perf curate`: a straightforward PyTorch CPU
implementation of the same classifier training (Demo-SCORE step classifier:
MLP [8, 8], ReLU, dropout 0.3, sigmoid; AdamW lr 1e-4, wd 0.1; batch 1024;
weight = label + 1/3; held-out BCE after every epoch, best state kept), one
candidate per training checkpoint, one after another.

Usage: bench_curate_torch.py DIR EPOCHS THREADS   (DIR from the Rust benchmark)
Prints JSON: seconds, epochs, candidates, best losses.
"""
import copy
import json
import os
import sys
import time

import numpy as np
import torch
from torch import nn


def load(d, name, dims):
    x = np.fromfile(os.path.join(d, f"{name}_x.f32"), dtype=np.float32).reshape(-1, dims)
    y = np.fromfile(os.path.join(d, f"{name}_y.f32"), dtype=np.float32)
    return torch.from_numpy(x), torch.from_numpy(y)


def main(d, epochs, threads):
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    meta = json.load(open(os.path.join(d, "meta.json")))
    dims = meta["dims"]
    vx, vy = load(d, "val", dims)
    bce = nn.BCEWithLogitsLoss(reduction="none")
    t0 = time.perf_counter()
    best_losses = []
    for k in range(meta["candidates"]):
        x, y = load(d, f"train{k}", dims)
        w = y + 1.0 / 3.0
        model = nn.Sequential(nn.Linear(dims, 8), nn.ReLU(), nn.Dropout(0.3),
                              nn.Linear(8, 8), nn.ReLU(), nn.Dropout(0.3), nn.Linear(8, 1))
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.1)
        best, best_state = float("inf"), None
        n = len(y)
        for _ in range(epochs):
            model.train()
            perm = torch.randperm(n)
            for i in range(0, n, 1024):
                idx = perm[i:i + 1024]
                loss = (bce(model(x[idx]).squeeze(-1), y[idx]) * w[idx]).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
            model.eval()
            with torch.no_grad():
                val = bce(model(vx).squeeze(-1), vy).mean().item()
            if val < best:
                best, best_state = val, copy.deepcopy(model.state_dict())
        best_losses.append(best)
    print(json.dumps({"seconds": time.perf_counter() - t0, "epochs": epochs,
                      "candidates": meta["candidates"], "best_losses": best_losses,
                      "torch": torch.__version__, "threads": threads}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
