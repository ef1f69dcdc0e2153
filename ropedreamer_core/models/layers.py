"""Small building blocks shared by the models."""

from __future__ import annotations

from torch import nn


def mlp(d_in: int, d_hidden: int, d_out: int, n_hidden: int) -> nn.Sequential:
    """``n_hidden`` ELU layers of width ``d_hidden`` between ``d_in`` and a linear ``d_out``."""
    layers: list[nn.Module] = []
    width = d_in
    for _ in range(n_hidden):
        layers += [nn.Linear(width, d_hidden), nn.ELU()]
        width = d_hidden
    layers.append(nn.Linear(width, d_out))
    return nn.Sequential(*layers)
