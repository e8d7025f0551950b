"""The two-hidden-layer ReLU MLP every actor and critic is built from, and its frozen float32
numpy copy for collection. A floor below `agents.networks` and `agents.equivariant`, which both
use it."""

from __future__ import annotations

import numpy as np
from torch import nn


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    """Two hidden ReLU layers."""
    return nn.Sequential(
        nn.Linear(inp, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, out),
    )


# Collecting steps the actors at tiny batches (B = 1 … E) every slot, where torch's per-call
# overhead per MLP call dominates; a float32 numpy copy of the weights, taken once per
# collection (the weights change only in updates), runs the same MLP in a fraction of that.
class NumpyMLP:
    """A frozen float32 copy of an `mlp` (Linear/ReLU stack)."""

    def __init__(self, seq: nn.Sequential) -> None:
        lins = [m for m in seq if isinstance(m, nn.Linear)]
        self.layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in lins]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x
