"""Interval bound propagation (IBP): sound output bounds of a ReLU/Tanh MLP over an input box.

Robust Sarsa's regularizer (:mod:`ssmdp.sarsa`) bounds how much Q′ can change when its action
moves inside an L∞ ball; this is the bound it trains on.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn


def interval_bounds(net: nn.Sequential, lower: Tensor, upper: Tensor) -> tuple[Tensor, Tensor]:
    """Bounds of ``net``'s output over the box ``lower ≤ input ≤ upper`` by interval propagation.

    The box travels as centre ``c`` and radius ``r``: a Linear layer maps it to ``W·c + b ± |W|·r``
    (exact for one affine map), a monotone activation maps the two ends. Sound for Linear, ReLU and
    Tanh (nested Sequentials are walked); anything else is refused rather than bounded wrongly.
    Differentiable, so the bounds can be trained on.
    """
    if lower.shape != upper.shape:
        raise ValueError(
            f"lower and upper must have one shape, got {tuple(lower.shape)} and {tuple(upper.shape)}"
        )
    if bool((lower > upper).any()):
        raise ValueError("interval_bounds: lower exceeds upper somewhere")
    centre, radius = (upper + lower) / 2, (upper - lower) / 2
    centre, radius = _propagate(net, centre, radius)
    return centre - radius, centre + radius


def _propagate(net: nn.Sequential, centre: Tensor, radius: Tensor) -> tuple[Tensor, Tensor]:
    if not isinstance(net, nn.Sequential):
        raise TypeError(f"interval_bounds walks an nn.Sequential, got {type(net).__name__}")
    for i, layer in enumerate(net):
        if isinstance(layer, nn.Sequential):
            centre, radius = _propagate(layer, centre, radius)
        elif isinstance(layer, nn.Linear):
            centre = F.linear(centre, layer.weight, layer.bias)
            radius = F.linear(radius, layer.weight.abs())
        elif isinstance(layer, nn.ReLU | nn.Tanh):
            lo, hi = layer(centre - radius), layer(centre + radius)
            centre, radius = (hi + lo) / 2, (hi - lo) / 2
        else:
            raise TypeError(
                f"interval_bounds: layer {i} is a {type(layer).__name__}; "
                "only Linear, ReLU and Tanh are bounded"
            )
    return centre, radius
