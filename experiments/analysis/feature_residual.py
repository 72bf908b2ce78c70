#!/usr/bin/python3
"""Splits a features run's representation error into its kinds.

usage: /usr/bin/python3 experiments/analysis/feature_residual.py RUN

Reads RUN/features.csv (held-out states x_1..x_n, analytic features
xi_1..xi_k, learned features xi_hat_1..xi_hat_k) and prints, per feature,
the relative RMS residual in % (residual over the target's spread, as
representation_err_pct) of least-squares fits:
  - xi ~ affine(xi_hat): the representation error itself (per analytic feature);
  - xi_hat ~ affine(xi), ~ cubic(xi): what of xi_hat is not a function of the
    analytic features (a warp within their span is fitted by the cubic);
  - xi_hat ~ cubic(xi) + affine(x): adds the state's own coordinates, so what
    remains is neither a warp of the features nor a linear leak of a direction
    outside their span.
A large drop from the second fit to the third means the learned feature leaks
a direction of state space the analytic features do not contain.
Needs numpy (/usr/bin/python3 has it).
"""
import itertools
import sys

import numpy as np

d = np.genfromtxt(sys.argv[1] + "/features.csv", delimiter=",", names=True)
names = d.dtype.names
cols = lambda prefix: np.stack([d[c] for c in names if c.startswith(prefix) and c[len(prefix):].isdigit()], 1)
X, xi, xh = cols("x_"), cols("xi_"), cols("xi_hat_")
one = np.ones((len(d), 1))


def fit(F, Y):
    c, *_ = np.linalg.lstsq(F, Y, rcond=None)
    r = Y - F @ c
    return np.sqrt((r**2).sum(0) / ((Y - Y.mean(0)) ** 2).sum(0)) * 100


def poly(Z, degree):
    terms = [one]
    for p in range(1, degree + 1):
        for idx in itertools.combinations_with_replacement(range(Z.shape[1]), p):
            terms.append(np.prod(Z[:, list(idx)], axis=1, keepdims=True))
    return np.hstack(terms)


fmt = lambda v: "  ".join(f"{x:.4f}" for x in v)
print(f"{len(d)} held-out states, n = {X.shape[1]}, k = {xi.shape[1]}; relative RMS residual %, per feature")
print("xi     ~ affine(xi_hat)             ", fmt(fit(np.hstack([one, xh]), xi)))
print("xi_hat ~ affine(xi)                 ", fmt(fit(poly(xi, 1), xh)))
print("xi_hat ~ cubic(xi)                  ", fmt(fit(poly(xi, 3), xh)))
print("xi_hat ~ cubic(xi) + affine(x)      ", fmt(fit(np.hstack([poly(xi, 3), X]), xh)))
