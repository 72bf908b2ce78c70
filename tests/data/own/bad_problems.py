"""Writes the faulty problem modules of pirl's validation tests
(tests/systems/user_module_test.cpp), one fault each:

    /usr/bin/python3 tests/data/own/bad_problems.py [output folder]
"""
import os
import sys

import torch


class Good(torch.nn.Module):
    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return -x

    @torch.jit.export
    def sigma(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full_like(x, 0.1)

    @torch.jit.export
    def features(self, x: torch.Tensor) -> torch.Tensor:
        return (x * x).sum(1, keepdim=True)

    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.5 * xi[:, 0]

    @torch.jit.export
    def terminal_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.1 * xi[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


class WrongDriftShape(Good):
    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return -x[:, 1:]


class Float32Sigma(Good):
    @torch.jit.export
    def sigma(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full_like(x, 0.1).float()


class NanFeatures(Good):
    @torch.jit.export
    def features(self, x: torch.Tensor) -> torch.Tensor:
        return torch.log(x[:, :1])  # log of a negative coordinate


class ThrowingCost(Good):
    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        raise RuntimeError("running_cost is not implemented")


class NoTerminal(torch.nn.Module):
    @torch.jit.export
    def drift(self, x: torch.Tensor) -> torch.Tensor:
        return -x

    @torch.jit.export
    def features(self, x: torch.Tensor) -> torch.Tensor:
        return (x * x).sum(1, keepdim=True)

    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        return 0.5 * xi[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


class CostFailsLater(Good):
    """Passes the probe (xi on the grid), fails where the paths go beyond xi = 4."""

    @torch.jit.export
    def running_cost(self, xi: torch.Tensor) -> torch.Tensor:
        if bool((xi > 4.0).any()):
            raise RuntimeError("running_cost: xi > 4 is outside the model")
        return 0.5 * xi[:, 0]


def main() -> None:
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
    os.makedirs(out, exist_ok=True)
    for name, m in [("good", Good()), ("wrong_drift_shape", WrongDriftShape()), ("float32_sigma", Float32Sigma()),
                    ("nan_features", NanFeatures()), ("throwing_cost", ThrowingCost()),
                    ("no_terminal", NoTerminal()), ("cost_fails_later", CostFailsLater())]:
        torch.jit.script(m).save(os.path.join(out, name + ".pt"))
    with open(os.path.join(out, "not_torchscript.pt"), "w") as f:
        f.write("this is not a TorchScript archive\n")


if __name__ == "__main__":
    main()
