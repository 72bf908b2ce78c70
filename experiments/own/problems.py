"""Writes the problem modules of pirl's "bring your own problem" examples.

Each module is a torch.nn.Module whose methods are the parts of a problem
(docs/own_problem.md): drift(x), sigma(x), features(x), running_cost(xi),
terminal_cost(xi), barrier(xi), and optionally lift(xi). They are scripted with
torch.jit.script and saved as TorchScript, which pirl (LibTorch) loads.

    /usr/bin/python3 experiments/own/problems.py [output folder]

writes radial.pt, radial_10k.pt, radial_sigma.pt, rotating_sigma.pt, anisotropic.pt, cubic.pt and value_3d.pt
(default: next to this script). Every method takes and returns float64
batches: x is [N, n], xi is [N, k]; costs return [N].
"""
import os
import sys

import torch


def h(xi: torch.Tensor) -> torch.Tensor:
    """The radial drift's rate: f(x) = -h(|x|^2) x."""
    return 1.0 / (1.0 + xi) + 0.25


class Radial(torch.nn.Module):
    """Example 1 (and 2, 4): f(x) = -h(|x|^2) x, xi = |x|^2, sigma = s I (built in).

    By Ito, with a = |sigma^T grad p|^2 and a b = grad p . f + 1/2 Tr(sigma sigma^T Hess p):
        alpha(xi)      = 4 s^2 xi
        alpha beta(xi) = n s^2 - 2 xi h(xi)
    """

    def __init__(self, n: int):
        super().__init__()
        self.n = n

    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        xi = (x * x).sum(1, keepdim=True)
        return -h(xi) * x

    @torch.jit.export
    def features(self, x: torch.Tensor) -> torch.Tensor:
        return (x * x).sum(1, keepdim=True)

    @torch.jit.export
    def lift(self, xi: torch.Tensor) -> torch.Tensor:
        # x = sqrt(xi / n) (1, ..., 1): p(x) = xi.
        return torch.sqrt(xi.clamp(min=0.0) / self.n).expand(xi.size(0), self.n).contiguous()

    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.5 * torch.log1p(xi[:, 0])

    @torch.jit.export
    def terminal_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.3 * xi[:, 0] / (1.0 + 0.5 * xi[:, 0])

    @torch.jit.export
    def barrier(self, xi: torch.Tensor) -> torch.Tensor:
        # Example 4: safe while |x|^2 < 2.5 (a sphere: a curved safe set in x).
        return 2.5 - xi[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


def s_of(xi: torch.Tensor) -> torch.Tensor:
    """Example 3's noise level: sigma(x) = s(|x|^2) I."""
    return 0.1 + 0.05 * torch.tanh(xi)


class RadialSigma(Radial):
    """Example 3: state-dependent diffusion sigma(x) = s(|x|^2) I, returned as its diagonal [N, n].

        alpha(xi)      = 4 s(xi)^2 xi
        alpha beta(xi) = n s(xi)^2 - 2 xi h(xi)
    """

    @torch.jit.export
    def sigma(self, x: torch.Tensor) -> torch.Tensor:
        xi = (x * x).sum(1, keepdim=True)
        return s_of(xi).expand(x.size(0), x.size(1)).contiguous()


class RotatingSigma(Radial):
    """sigma(x) = s(|x|^2) R(x), R(x) a rotation of the first two axes by the angle x_0 ([N, n, n]).

    sigma sigma^T = s^2 I, so alpha and alpha beta are those of RadialSigma.
    """

    @torch.jit.export
    def sigma(self, x: torch.Tensor) -> torch.Tensor:
        N, n = x.size(0), x.size(1)
        xi = (x * x).sum(1)
        c, s = torch.cos(x[:, 0]), torch.sin(x[:, 0])
        R = torch.eye(n, dtype=x.dtype, device=x.device).repeat(N, 1, 1)
        R[:, 0, 0] = c
        R[:, 0, 1] = -s
        R[:, 1, 0] = s
        R[:, 1, 1] = c
        return s_of(xi).view(N, 1, 1) * R


class Anisotropic(Radial):
    """Example 5: f(x) = -D x with D = diag(0.2 .. 1.8): |x|^2 is not an exact feature
    (grad p . f = -2 sum_j d_j x_j^2 varies on the spheres), so Assumption 1 fails."""

    def __init__(self, n: int):
        super().__init__(n)
        self.d = torch.linspace(0.2, 1.8, n, dtype=torch.float64)

    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return -self.d.to(x.dtype) * x


class Cubic(torch.nn.Module):
    """The built-in "cubic" drift, f(x) = -theta x^3, as a module: the benchmark
    experiments/benchmarks/module_drift.sh times its paths/s against the built-in."""

    def __init__(self, theta: float):
        super().__init__()
        self.theta = theta

    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return -self.theta * x * x * x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.drift(x)


class Value3d(torch.nn.Module):
    """Example 6: the paper's 3-d value problem (experiments/value_3d.json), every part in Python:
    f(x) = A x, p(x) = W x, r(xi) = r_T(xi) = 0.5 |xi|^2."""

    def __init__(self):
        super().__init__()
        self.A = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
        self.W = torch.tensor([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)

    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.A.t()

    @torch.jit.export
    def features(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.W.t()

    @torch.jit.export
    def lift(self, xi: torch.Tensor) -> torch.Tensor:
        # The minimum-norm state with W x = xi (the built-in linear features' lift).
        return torch.stack([0.5 * xi[:, 0], 0.5 * xi[:, 0], xi[:, 1]], 1)

    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.5 * (xi * xi).sum(1)

    @torch.jit.export
    def terminal_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.5 * (xi * xi).sum(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


def main() -> None:
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
    os.makedirs(out, exist_ok=True)
    for name, module in [("radial", Radial(100)), ("radial_10k", Radial(10000)),
                         ("radial_sigma", RadialSigma(100)), ("rotating_sigma", RotatingSigma(3)),
                         ("anisotropic", Anisotropic(100)), ("cubic", Cubic(1.0)), ("value_3d", Value3d())]:
        path = os.path.join(out, name + ".pt")
        torch.jit.script(module).save(path)
        print("wrote", path)


if __name__ == "__main__":
    main()
