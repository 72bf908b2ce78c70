#!/usr/bin/python3
"""How well do the normal equations solve a decoder's projected output layer?

usage: /usr/bin/python3 experiments/analysis/projection_conditioning.py RUN [STATES]

RUN is a `pirl features` run (or a restart_<i>/ folder of one) of a 3-d config with linear analytic features
and a quadratic cost (experiments/features_3d.json and its sweeps). It reads
the model that the polish left (RUN/checkpoint.pt), evaluates the decoder's
hidden activations H on STATES (default 5,000) scrambled Sobol states of the
box, and solves the output layer's ridge least squares (features/learn.cpp,
OutputProjection: A = [H, 1], ridge 1e-12 times the mean diagonal of A'A/N)
twice: by the normal equations (the "varpro" refit's solve) and by QR of
[A/sqrt(N); sqrt(ridge) I] (the projected polish's). It prints cond(A), the
two solutions' relative difference, the ridge loss at each and the gradient
of that loss in the output layer at each. Needs torch (/usr/bin/python3).
"""
import sys

import torch

import polished_run

torch.set_default_dtype(torch.float64)
run = sys.argv[1]
states = int(sys.argv[2]) if len(sys.argv) > 2 else 5000
r = polished_run.load(run, "projection_conditioning.py")
X = r.lo + (r.hi - r.lo) * torch.quasirandom.SobolEngine(r.n, scramble=True, seed=1).draw(states).double()
C = r.cost(X).unsqueeze(1)
with torch.no_grad():
    H = r.hidden("decoder", r.encode(X))
N = H.shape[0]
A = torch.cat([H, torch.ones(N, 1)], 1)
G = A.T @ A / N
ridge = 1e-12 * G.diagonal().mean().item()
w_ne = torch.linalg.solve(G + ridge * torch.eye(G.shape[0]), A.T @ C / N)
Aa = torch.cat([A / N**0.5, ridge**0.5 * torch.eye(A.shape[1])])
Ca = torch.cat([C / N**0.5, torch.zeros(A.shape[1], 1)])
Q, R = torch.linalg.qr(Aa)
w_qr = torch.linalg.solve_triangular(R, Q.T @ Ca, upper=True)
s = torch.linalg.svdvals(A)


def loss(w):
    return (((A @ w - C) ** 2).mean() + ridge * (w**2).sum()).item()


def grad(w):
    return (2 * (A.T @ (A @ w - C) / N + ridge * w)).norm().item()


print("%d states, decoder hidden width %d: cond(A) %.3e, cond(A'A/N + ridge) <= %.3e"
      % (N, H.shape[1], (s[0] / s[-1]).item(), (G.diagonal().sum() / ridge).item()))
print("|w_normal - w_qr| / |w_qr| = %.3e   (|w_qr| = %.3e)" % (((w_ne - w_qr).norm() / w_qr.norm()).item(), w_qr.norm()))
print("ridge loss: normal equations %.12e, QR %.12e" % (loss(w_ne), loss(w_qr)))
print("its gradient in w: normal equations %.3e, QR %.3e" % (grad(w_ne), grad(w_qr)))
