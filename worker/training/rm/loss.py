"""Bradley-Terry preference loss (seed eq. ``rm_loss``, appendix "Reward Model Formulation")."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def preference_probability(r_preferred: Tensor, r_other: Tensor) -> Tensor:
    """P(preferred > other) = sigmoid(r_preferred - r_other), elementwise, shapes [B] -> [B]."""
    return torch.sigmoid(r_preferred - r_other)


def bradley_terry_loss(r_preferred: Tensor, r_other: Tensor, target: Tensor | None = None) -> Tensor:
    """Mean Bradley-Terry loss over B window pairs.

    ``l_RM = E[-log sigmoid(r_HF(w_1) - r_HF(w_2))]`` with w_1 from the preferred trajectory
    (tau_1 > tau_2). With a soft target p = P(tau_1 > tau_2) (0.5 for ``not_sure``) it is
    the cross-entropy ``E[-p log sigmoid(d) - (1 - p) log sigmoid(-d)]``, d = r_1 - r_2,
    which is the equation above when p = 1.

    Guard: ``-log sigmoid(d)`` is computed as ``softplus(-d) = log(1 + exp(-d))`` in its stable
    form (``F.logsigmoid``), never as ``log(sigmoid(d))``, which gives ``log(0) = -inf`` once
    sigmoid underflows (d < -88 in float32). The model's Tanh output keeps |d| <= 2, but
    ensembles or other heads can pass larger scores.

    r_preferred, r_other: [B] scores; target: [B] in [0, 1] or None (all 1). Returns a scalar.
    """
    if r_preferred.shape != r_other.shape or r_preferred.ndim != 1:
        raise ValueError(f"scores must both be [B], got {list(r_preferred.shape)} and {list(r_other.shape)}")
    d = r_preferred - r_other
    if target is None:
        return -F.logsigmoid(d).mean()
    if target.shape != d.shape:
        raise ValueError(f"target must be [B] = {list(d.shape)}, got {list(target.shape)}")
    return -(target * F.logsigmoid(d) + (1.0 - target) * F.logsigmoid(-d)).mean()
