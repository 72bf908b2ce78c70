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
import json
import os
import sys

import torch

torch.set_default_dtype(torch.float64)
run = sys.argv[1]
states = int(sys.argv[2]) if len(sys.argv) > 2 else 5000
# A restart's folder (restart_<i>/) has its run's config one level up.
cfg_path = run + "/config.resolved.json"
if not os.path.exists(cfg_path):
    cfg_path = os.path.dirname(os.path.abspath(run)) + "/config.resolved.json"
cfg = json.load(open(cfg_path))
if cfg["features"]["type"] != "linear" or cfg["cost"]["type"] != "quadratic":
    sys.exit("projection_conditioning.py: needs linear features and a quadratic cost")
W = torch.tensor(cfg["features"]["W"], dtype=torch.float64)
wc = torch.tensor(cfg["cost"]["weights"], dtype=torch.float64)
ae = cfg["autoencoder"]
n = W.shape[1]
lo = torch.tensor(ae["lower"] if isinstance(ae["lower"], list) else [ae["lower"]] * n, dtype=torch.float64)
hi = torch.tensor(ae["upper"] if isinstance(ae["upper"], list) else [ae["upper"]] * n, dtype=torch.float64)

# The checkpoint is a pirl checked file: a 24-byte header, then a torch archive.
payload = open(run + "/checkpoint.pt", "rb").read()[24:]
tmp = "/tmp/projection_conditioning_%d.pt" % abs(hash(run))
open(tmp, "wb").write(payload)
m = torch.jit.load(tmp)
P = {k: v.detach().double() for k, v in m.named_parameters()}
B = {k: v.detach().double() for k, v in m.named_buffers()}


def layers(prefix):
    i = 0
    while "%s.l%d.weight" % (prefix, i) in P:
        i += 1
    return i


def hidden(prefix, h):
    for i in range(layers(prefix) - 1):
        h = torch.tanh(h @ P["%s.l%d.weight" % (prefix, i)].T + P["%s.l%d.bias" % (prefix, i)])
    return h


def mlp(prefix, h):
    last = layers(prefix) - 1
    return hidden(prefix, h) @ P["%s.l%d.weight" % (prefix, last)].T + P["%s.l%d.bias" % (prefix, last)]


X = lo + (hi - lo) * torch.quasirandom.SobolEngine(n, scramble=True, seed=1).draw(states).double()
C = (((X @ W.T) ** 2) * wc).sum(1, keepdim=True)
with torch.no_grad():
    H = hidden("decoder", mlp("encoder", (X - B["centre"]) * B["inv_half"]))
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
