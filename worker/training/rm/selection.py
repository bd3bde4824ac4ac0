"""Which candidate pairs a train batch asks people about: scores from the parent RM (ensemble),
and the choice of the top-scored pairs beside a share of uniformly drawn ones.

* ``disagreement``: the std over ensemble members of ``P_m(a > b)`` (B-Pref's disagreement
  sampling); it needs an ensemble, a single RM gives 0 for every pair.
* ``entropy``: the binary entropy (bits) of the members' mean ``P(a > b)``: 1 for a pair the RM
  cannot tell apart, 0 for one it is sure of.
* ``uniform``: every pair scores the same; the choice is a uniform draw.

``P_m(a > b)`` is the one of :func:`worker.training.rm.ensemble.preference_probabilities` (the
sigmoid of the mean over aligned windows of ``r_m(w_a) - r_m(w_b)``), computed here from each
trajectory's windows scored once, so that thousands of candidate pairs over a few hundred
trajectories cost a few hundred trajectory passes.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch import nn

from worker.training.rm.ensemble import RewardEnsemble
from worker.training.rm.windows import Trajectory, sliding_windows

Strategy = Literal["uniform", "disagreement", "entropy"]
STRATEGIES: tuple[Strategy, ...] = ("uniform", "disagreement", "entropy")


@torch.no_grad()
def candidate_probabilities(
    model: nn.Module, trajectories: Sequence[Trajectory], pairs: Sequence[tuple[int, int]]
) -> np.ndarray:
    """P_m(a > b) for each member m and each pair ``(a, b)`` of indices into ``trajectories``:
    float [k, P] (k = 1 for a single RM). A pair shorter than the window gets 0.5.

    With ``s_m(t) = cumulative sum of r_m`` over trajectory t's windows in row order
    ``window * n_hands + hand`` and ``n = (min(H_a, H_b) - M + 1) * n_hands`` aligned windows,
    ``P_m(a > b) = sigmoid((s_m(a)[n - 1] - s_m(b)[n - 1]) / n)``.
    """
    window = int(getattr(model, "window", 8))
    scorer = model.member_scores if isinstance(model, RewardEnsemble) else (lambda x: model(x)[None])
    device = next(iter(model.parameters())).device
    members = len(model) if isinstance(model, RewardEnsemble) else 1
    sums: list[np.ndarray] = []  # per trajectory: float64 [k, K * n_hands]
    for trajectory in trajectories:
        windows = sliding_windows(trajectory.frames(), window)
        flat = windows.reshape(-1, windows.shape[-1])
        if flat.shape[0] == 0:
            sums.append(np.zeros((members, 0)))
            continue
        scores = scorer(torch.from_numpy(np.ascontiguousarray(flat)).to(device)).cpu().double().numpy()
        sums.append(np.cumsum(scores, axis=1))
    out = np.full((members, len(pairs)), 0.5)
    for j, (a, b) in enumerate(pairs):
        ta, tb = trajectories[a], trajectories[b]
        n = (min(ta.length, tb.length) - window + 1) * ta.n_hands
        if n > 0:
            delta = (sums[a][:, n - 1] - sums[b][:, n - 1]) / n
            out[:, j] = 1.0 / (1.0 + np.exp(-delta))
    return out


def selection_scores(probabilities: np.ndarray, strategy: Strategy) -> np.ndarray:
    """float [P] from P_m(a > b) [k, P]: larger is more worth a human label."""
    if strategy == "disagreement":
        return probabilities.std(axis=0)
    if strategy == "entropy":
        p = np.clip(probabilities.mean(axis=0), 1e-12, 1 - 1e-12)
        return -(p * np.log2(p) + (1 - p) * np.log2(1 - p))
    if strategy == "uniform":
        return np.zeros(probabilities.shape[1])
    raise ValueError(f"pair selection must be one of {', '.join(STRATEGIES)}, got {strategy!r}")


def choose(
    groups: Sequence[str], scores: np.ndarray, n: int, uniform_share: float, seed: int
) -> list[tuple[int, bool]]:
    """``n`` candidate indices (fewer when there are fewer candidates), as ``(index, uniform)``.

    The ``n`` are spread over the groups (tasks) round-robin and returned interleaved, as a uniform
    batch's are. Within a group of quota q, ``round(uniform_share * q)`` candidates are drawn uniformly (``uniform``
    True) and the rest are the group's highest scores among those left (ties in draw order)."""
    if not 0.0 <= uniform_share <= 1.0:
        raise ValueError(f"uniform_share must be in [0, 1], got {uniform_share}")
    rng = random.Random(seed)
    members: dict[str, list[int]] = {}
    for index, group in enumerate(groups):
        members.setdefault(group, []).append(index)
    quota = dict.fromkeys(members, 0)
    while sum(quota.values()) < min(n, len(groups)):
        for group in members:
            if quota[group] < len(members[group]) and sum(quota.values()) < n:
                quota[group] += 1
    per_group: list[list[tuple[int, bool]]] = []
    for group, indices in members.items():
        order = list(indices)
        rng.shuffle(order)
        drawn = order[: round(uniform_share * quota[group])]
        rest = sorted(order[len(drawn) :], key=lambda i: -scores[i])  # stable: draw order breaks ties
        per_group.append([(i, True) for i in drawn] + [(i, False) for i in rest[: quota[group] - len(drawn)]])
    # Interleaved over the groups, as a uniform batch's pairs are.
    return [pick for picks in itertools.zip_longest(*per_group) for pick in picks if pick is not None]
