#!/usr/bin/python3
"""Splits the drift of learned features into advection and curvature parts.

usage: /usr/bin/python3 experiments/analysis/level_set_drift.py RUN/encoder.pt

For the features_3d system (dx = Ax dt + dW on the box [0, 1]^3) and each
learned feature p of encoder.pt, prints the variation within level sets of
p (40 quantile bins on 4,000 uniform states, about each bin's linear trend
in p, over the part's mean square) of
  - the advection part   grad p . A x,
  - the curvature part   1/2 laplacian p,
  - their sum, the drift (what Assumption 1 needs constant on level sets),
  - the diffusion        a = |grad p|^2.
Needs Debian's python3-torch (/usr/bin/python3).
"""
import sys

import torch

m = torch.jit.load(sys.argv[1])
torch.manual_seed(0)
X = torch.rand(4000, 3, dtype=torch.float32).requires_grad_(True)
A = torch.tensor([[1.0, 0, 1], [0, 1, -1], [0, 0, 1]])
P = m(X)
for i in range(P.shape[1]):
    p = P[:, i]
    (g,) = torch.autograd.grad(p.sum(), X, create_graph=True)
    lap = sum(torch.autograd.grad(g[:, j].sum(), X, retain_graph=True)[0][:, j] for j in range(3))
    adv = (g * (X @ A.T)).sum(1)
    drift = adv + 0.5 * lap
    a = (g * g).sum(1)
    pd = p.detach().contiguous()
    idx = torch.bucketize(pd, torch.quantile(pd, torch.linspace(0, 1, 41))[1:-1].contiguous())

    def within(v):
        v = v.detach()
        tot, n = 0.0, 0
        for b in range(40):
            s = idx == b
            if s.sum() < 3:
                continue
            pp, vv = pd[s] - pd[s].mean(), v[s] - v[s].mean()
            slope = (pp * vv).sum() / (pp * pp).sum().clamp_min(1e-30)
            tot += float(((vv - slope * pp) ** 2).sum())
            n += int(s.sum())
        return tot / n / float((v**2).mean())

    print("feature %d: within-level-set variation / mean square: advection %.4g, curvature %.4g, drift %.4g, "
          "diffusion %.4g" % (i + 1, within(adv), within(0.5 * lap), within(drift), within(a)))
