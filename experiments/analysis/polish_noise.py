#!/usr/bin/python3
"""Is a learned feature's leak fitted to the polish states' sampling noise?

usage: /usr/bin/python3 experiments/analysis/polish_noise.py RUN [SUBSETS]

RUN is a `pirl features` run of a config with linear analytic features
(features.W) and a quadratic cost in them (cost.weights), on a grid
(autoencoder.grid_step), such as experiments/features_3d.json. It reads the
model that the polish left (RUN/checkpoint.pt, written after the polish; the
refit changes only the decoder and writes no checkpoint) and, per learned
feature j:

  - splits p_j on the grid into a cubic of the analytic features plus a
    linear function of x outside their span: the leak v_j(x), the component
    that representation_err_pct counts and no refit can remove;
  - moves p_j along its leak, p_j - e v_j, and finds the e that minimises
    L_RC (with the decoder held) on the whole grid, on SUBSETS (default 20)
    random subsets of 5,000 grid states (as polish_sampling "subset" draws
    them), and on as many 5,000-point scrambled Sobol sets in the box
    (polish_sampling "sobol").

e = 1 on the grid means the whole grid's L_RC would remove the leak
entirely: the polish kept it because its own 5,000 states favour it. The
spread of e over the subsets is the sampling noise the polish can fit; the
Sobol sets' is far smaller. Needs torch (/usr/bin/python3 has it).
"""
import sys

import torch

import polished_run

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)
run = sys.argv[1]
subsets = int(sys.argv[2]) if len(sys.argv) > 2 else 20
r = polished_run.load(run, "polish_noise.py")
W, w, lo, hi, n = r.W, r.w, r.lo, r.hi, r.n
ae = r.cfg["autoencoder"]
enc, dec, cost = r.encode, r.decode, r.cost

axes = [torch.arange(lo[j], hi[j] + 1e-9, ae["grid_step"]) for j in range(n)]
X = torch.cartesian_prod(*axes)
with torch.no_grad():
    Pz, C = enc(X), cost(X)
XI = X @ W.T


def cubic(Z):
    cols = [torch.ones(Z.shape[0])]
    k = Z.shape[1]
    for a in range(k):
        cols.append(Z[:, a])
        for b in range(a, k):
            cols.append(Z[:, a] * Z[:, b])
            for c in range(b, k):
                cols.append(Z[:, a] * Z[:, b] * Z[:, c])
    return torch.stack(cols, 1)


F = cubic(XI)
# The directions of x outside the features' span: x minus its projection on span(W).
Xo = X - (X @ torch.linalg.pinv(W) @ W)
basis = torch.linalg.svd(Xo - Xo.mean(0), full_matrices=False)
Q = basis.U[:, basis.S > 1e-8 * basis.S[0]] * basis.S[basis.S > 1e-8 * basis.S[0]]  # centred outside directions
gen = torch.Generator().manual_seed(0)


def e_opt(idx, j, v):
    e = torch.zeros(1, requires_grad=True)
    Z = Pz[idx].clone()
    Z[:, j] = Z[:, j] - e * v
    L = ((dec(Z).squeeze(1) - C_at(idx)) ** 2).mean()
    g1, = torch.autograd.grad(L, e, create_graph=True)
    g2, = torch.autograd.grad(g1, e)
    return -(g1 / g2).item()


def sobol_sets(s):
    u = torch.quasirandom.SobolEngine(n, scramble=True, seed=s).draw(5000).double()
    return lo + (hi - lo) * u


for j in range(Pz.shape[1]):
    A = torch.cat([F, Q], 1)
    coef = torch.linalg.lstsq(A, Pz[:, j : j + 1]).solution.squeeze(1)
    v = Q @ coef[F.shape[1] :]
    spread = Pz[:, j].std().item()
    print("learned feature %d: leak rms %.3e (%.4f %% of the feature's spread)" % (j + 1, v.std().item(),
                                                                                  100 * v.std().item() / spread))
    C_at = lambda idx: C[idx]
    grid = e_opt(torch.arange(X.shape[0]), j, v)
    sub = torch.tensor([e_opt(i, j, v[i]) for i in (torch.randperm(X.shape[0], generator=gen)[:5000]
                                                     for _ in range(subsets))])
    # Sobol sets are off the grid: their features, costs and leak by the same fits.
    sob = []
    for s in range(subsets):
        Xs = sobol_sets(s)
        with torch.no_grad():
            Ps = enc(Xs)
        Xso = Xs - (Xs @ torch.linalg.pinv(W) @ W) - Xo.mean(0)
        Qs = Xso @ basis.Vh[basis.S > 1e-8 * basis.S[0]].T
        vs = Qs @ coef[F.shape[1] :]
        e = torch.zeros(1, requires_grad=True)
        Z = Ps.clone()
        Z[:, j] = Z[:, j] - e * vs
        L = ((dec(Z).squeeze(1) - cost(Xs)) ** 2).mean()
        g1, = torch.autograd.grad(L, e, create_graph=True)
        g2, = torch.autograd.grad(g1, e)
        sob.append(-(g1 / g2).item())
    sob = torch.tensor(sob)
    print("  L_RC-optimal move along it (1 = remove it): whole grid %.3f; %d random 5,000-state subsets %.3f +- %.3f;"
          " %d Sobol sets %.3f +- %.3f" % (grid, subsets, sub.mean(), sub.std(), subsets, sob.mean(), sob.std()))
