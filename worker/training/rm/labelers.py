"""Labeler models of the RM loss: one learned parameter per labeler (``RMTrainConfig.labeler_model``).

- ``none``: every label counts the same; the trainer's Bradley-Terry loss on window pairs, and
  no parameters here.
- ``mistake``: labeler u flips its answer with probability ``eps_u = 0.5 * sigmoid(theta_u)``, in
  [0, 0.5), starting at `INITIAL_EPS` (`mistake_model_loss`).
- ``temperature``: labeler u is Bradley-Terry with inverse temperature ``beta_u = exp(rho_u)``,
  starting at `INITIAL_BETA` (`temperature_model_loss`). The RM's scale and the betas trade off
  (``beta * delta`` is what the likelihood sees), so only ratios between labelers are meaningful.

Both take the label's whole pair: ``delta`` is the RM's return difference of the pair, the sum of
``r(w_preferred) - r(w_other)`` over all its aligned window pairs (every start and hand), so a
long pair can be predicted with near certainty and a flip stands out as one.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from typing import Any, Literal, get_args

import numpy as np
import torch
from torch import Tensor, nn

from worker.training.rm.loss import mistake_model_loss, temperature_model_loss
from worker.training.rm.windows import WindowDataset

LabelerModelName = Literal["none", "mistake", "temperature"]
LABELER_MODELS: tuple[str, ...] = get_args(LabelerModelName)
INITIAL_EPS = 0.05
"""Every labeler's flip probability at the start of a run: small, most labels are taken at face value."""
INITIAL_BETA = 1.0
"""Every labeler's inverse temperature at the start of a run: plain Bradley-Terry."""
PARAMETER = {"mistake": "eps", "temperature": "beta"}
"""The name each labeler model's per-labeler estimate goes by in cards, metrics and reports."""


class LabelerNoise(nn.Module):
    """The per-labeler parameters of one labeler model; entry u belongs to ``labelers[u]``.

    ``raw`` [U] is unconstrained (theta_u or rho_u); `values` maps it to eps_u or beta_u.
    """

    def __init__(self, kind: str, labelers: Sequence[Hashable | None]) -> None:
        super().__init__()
        if kind not in PARAMETER:
            raise ValueError(f"labeler model must be one of {sorted(PARAMETER)}, got {kind!r}")
        self.kind = kind
        self.labelers = tuple(labelers)
        self._index = {key: u for u, key in enumerate(self.labelers)}
        if len(self._index) != len(self.labelers):
            raise ValueError("each labeler must appear once")
        if kind == "mistake":
            start = math.log(2 * INITIAL_EPS / (1 - 2 * INITIAL_EPS))  # 0.5 * sigmoid(start) = INITIAL_EPS
        else:
            start = math.log(INITIAL_BETA)
        self.raw = nn.Parameter(torch.full((len(self.labelers),), start))

    def indices(self, keys: Sequence[Hashable | None]) -> Tensor:
        """int64 [len(keys)]: the parameter index of each labeler key (KeyError for one not known)."""
        return torch.tensor([self._index[key] for key in keys], dtype=torch.int64, device=self.raw.device)

    def values(self) -> Tensor:
        """[U]: eps_u in [0, 0.5) for ``mistake``, beta_u > 0 for ``temperature``."""
        if self.kind == "mistake":
            return 0.5 * torch.sigmoid(self.raw)
        return torch.exp(self.raw)

    def loss(self, delta: Tensor, labeler_index: Tensor, target: Tensor | None = None) -> Tensor:
        """Mean NLL of B labels: delta [B] return differences, labeler_index [B] int64, target [B] | None."""
        value = self.values()[labeler_index]
        if self.kind == "mistake":
            return mistake_model_loss(delta, value, target)
        return temperature_model_loss(delta, value, target)

    def estimates(self, labels: Mapping[Hashable | None, int]) -> dict[str, Any]:
        """The learned values as JSON for a card or a row: ``{"model", "parameter", "labelers":
        [{"labeler_id", "labels", <parameter>}]}``, ``labels`` being each labeler's training labels."""
        name = PARAMETER[self.kind]
        values = self.values().detach().cpu().tolist()
        return {
            "model": self.kind,
            "parameter": name,
            "labelers": [
                {"labeler_id": key, "labels": int(labels.get(key, 0)), name: float(value)}
                for key, value in zip(self.labelers, values, strict=True)
            ],
        }


def labelers_of(*datasets: WindowDataset | None) -> list[Hashable | None]:
    """Every labeler of the datasets' pairs, once each, in order of first appearance."""
    seen: dict[Hashable | None, None] = {}
    for ds in datasets:
        if ds is not None:
            seen.update(dict.fromkeys(ds.pair_labelers))
    return list(seen)


def label_counts(ds: WindowDataset) -> dict[Hashable | None, int]:
    """Labels per labeler among the pairs of ``ds`` that have at least one window (those the loss sees)."""
    has_windows = np.bincount(ds.pair_index, minlength=ds.num_pairs) > 0
    counts: dict[Hashable | None, int] = {}
    for key, used in zip(ds.pair_labelers, has_windows, strict=True):
        if used:
            counts[key] = counts.get(key, 0) + 1
    return counts


def mean_estimates(
    estimates: Sequence[Mapping[str, Any]], labels: Mapping[Hashable | None, int]
) -> dict[str, Any]:
    """An ensemble's estimates: each labeler's value averaged over the members that have it, with
    ``labels`` (the training labels before bootstrapping) as its label count."""
    if not estimates:
        raise ValueError("no estimates to average")
    kind, name = estimates[0]["model"], estimates[0]["parameter"]
    values: dict[Hashable | None, list[float]] = {}
    for member in estimates:
        for row in member["labelers"]:
            values.setdefault(row["labeler_id"], []).append(float(row[name]))
    return {
        "model": kind,
        "parameter": name,
        "labelers": [
            {"labeler_id": key, "labels": int(labels.get(key, 0)), name: float(np.mean(vals))}
            for key, vals in values.items()
        ],
    }
