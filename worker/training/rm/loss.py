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


def mistake_model_loss(delta: Tensor, eps: Tensor, target: Tensor | None = None) -> Tensor:
    """Mean negative log-likelihood of B labels under the mistake labeler model.

    ``P(label) = (1 - eps_u) * sigma(delta) + eps_u * (1 - sigma(delta))``: labeler u answers as
    Bradley-Terry would with probability ``1 - eps_u`` and flips the answer with probability
    ``eps_u``, where ``delta`` is the RM's return difference of the pair, preferred minus other.
    With a soft target p (0.5 for ``not_sure``) it is the cross-entropy
    ``-p log P(label) - (1 - p) log(1 - P(label))``, as in `bradley_terry_loss`; ``1 - P(label)``
    is the same equation with ``-delta``. At eps = 0 this is `bradley_terry_loss` of delta
    exactly; at eps = 0.5 it is log 2 whatever delta is (the labels carry no information).

    Guard: ``log P`` is ``logaddexp(log(1 - eps) + logsigmoid(delta), log(eps) + logsigmoid(-delta))``,
    finite for any delta, since a return difference summed over many windows saturates sigmoid.

    delta: [B] return differences; eps: [B] flip probabilities in [0, 0.5] of each label's labeler;
    target: [B] in [0, 1] or None (all 1). Returns a scalar.
    """
    if delta.ndim != 1 or eps.shape != delta.shape:
        raise ValueError(f"delta and eps must both be [B], got {list(delta.shape)} and {list(eps.shape)}")
    keep, flip = torch.log1p(-eps), torch.log(eps)
    log_p = torch.logaddexp(keep + F.logsigmoid(delta), flip + F.logsigmoid(-delta))
    if target is None:
        return -log_p.mean()
    if target.shape != delta.shape:
        raise ValueError(f"target must be [B] = {list(delta.shape)}, got {list(target.shape)}")
    log_q = torch.logaddexp(keep + F.logsigmoid(-delta), flip + F.logsigmoid(delta))
    return -(target * log_p + (1.0 - target) * log_q).mean()


def temperature_model_loss(delta: Tensor, beta: Tensor, target: Tensor | None = None) -> Tensor:
    """Mean negative log-likelihood of B labels under the temperature labeler model.

    ``P(label) = sigma(beta_u * delta)``: labeler u is Bradley-Terry with its own inverse
    temperature ``beta_u > 0`` (large: decisive and consistent, near 0: close to coin flips), where
    ``delta`` is the RM's return difference of the pair, preferred minus other. A soft target
    (0.5 for ``not_sure``) gives the cross-entropy of `bradley_terry_loss`; at beta = 1 it is
    `bradley_terry_loss` of delta.

    delta: [B] return differences; beta: [B] of each label's labeler; target: [B] in [0, 1] or
    None (all 1). Returns a scalar.
    """
    if delta.ndim != 1 or beta.shape != delta.shape:
        raise ValueError(f"delta and beta must both be [B], got {list(delta.shape)} and {list(beta.shape)}")
    return bradley_terry_loss(beta * delta, torch.zeros_like(delta), target)
