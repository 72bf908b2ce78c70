"""The model that a `pirl features` polish left, for the analysis scripts.

load(run, script) reads RUN/config.resolved.json (or, for a restart_<i>/
folder, its run's, one level up) and RUN/checkpoint.pt (written after the
polish; the refit changes only the decoder and writes no checkpoint). It
needs linear analytic features and a quadratic cost (experiments/features_3d.json
and its sweeps) and returns a PolishedRun: the analytic features W, the cost
weights w, the box lo, hi, and the encoder and decoder in float64.
"""
import json
import os
import sys

import torch


class PolishedRun:
    def __init__(self, cfg, params, buffers):
        self.cfg = cfg
        self.W = torch.tensor(cfg["features"]["W"], dtype=torch.float64)
        self.w = torch.tensor(cfg["cost"]["weights"], dtype=torch.float64)
        ae = cfg["autoencoder"]
        n = self.W.shape[1]
        self.n = n
        self.lo = torch.tensor(ae["lower"] if isinstance(ae["lower"], list) else [ae["lower"]] * n, dtype=torch.float64)
        self.hi = torch.tensor(ae["upper"] if isinstance(ae["upper"], list) else [ae["upper"]] * n, dtype=torch.float64)
        self.P = params
        self.B = buffers

    def layers(self, prefix):
        i = 0
        while "%s.l%d.weight" % (prefix, i) in self.P:
            i += 1
        return i

    def hidden(self, prefix, h):
        """The last hidden layer's activations of the tanh MLP `prefix`."""
        for i in range(self.layers(prefix) - 1):
            h = torch.tanh(h @ self.P["%s.l%d.weight" % (prefix, i)].T + self.P["%s.l%d.bias" % (prefix, i)])
        return h

    def mlp(self, prefix, h):
        last = self.layers(prefix) - 1
        return self.hidden(prefix, h) @ self.P["%s.l%d.weight" % (prefix, last)].T + self.P["%s.l%d.bias" % (prefix, last)]

    def encode(self, x):
        return self.mlp("encoder", (x - self.B["centre"]) * self.B["inv_half"])

    def decode(self, xi):
        return self.mlp("decoder", xi)

    def cost(self, x):
        return ((x @ self.W.T) ** 2 * self.w).sum(1)


def load(run, script):
    cfg_path = run + "/config.resolved.json"
    if not os.path.exists(cfg_path):  # a restart's folder: its run's config
        cfg_path = os.path.dirname(os.path.abspath(run)) + "/config.resolved.json"
    cfg = json.load(open(cfg_path))
    if cfg["features"]["type"] != "linear" or cfg["cost"]["type"] != "quadratic":
        sys.exit(script + ": needs linear features and a quadratic cost")
    # The checkpoint is a pirl checked file: a 24-byte header, then a torch archive.
    payload = open(run + "/checkpoint.pt", "rb").read()[24:]
    tmp = "/tmp/%s_%d.pt" % (os.path.splitext(script)[0], abs(hash(run)))
    open(tmp, "wb").write(payload)
    m = torch.jit.load(tmp)
    params = {k: v.detach().double() for k, v in m.named_parameters()}
    buffers = {k: v.detach().double() for k, v in m.named_buffers()}
    return PolishedRun(cfg, params, buffers)
