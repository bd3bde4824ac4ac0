"""An ensemble of reward models on bootstrap samples, and its disagreement per candidate pair.

Member m trains on a bootstrap sample of the training labels (labels drawn with replacement,
each with all of its windows, so the split by pair still holds) from its own seed; all
members share one validation split. As a reward the ensemble is the mean of its members.

Disagreement of a candidate pair (a, b): the std over members of
``P_m(a > b) = sigmoid(mean_k [r_m(w_a,k) - r_m(w_b,k)])``, the mean over the pair's aligned
windows k (all hands). A pair sampler can prefer the pairs with the largest value.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from worker.training.rm.config import ProgressFn, RMTrainConfig
from worker.training.rm.labelers import label_counts, mean_estimates
from worker.training.rm.model import RewardModel
from worker.training.rm.trainer import RewardModelTrainer, TrainResult, init_model
from worker.training.rm.training_data import prepare_data
from worker.training.rm.windows import LabelledPair, PreferencePair, Trajectory, build_window_dataset


class RewardEnsemble(nn.Module):
    """k reward models; ``forward(windows [..., M * 44]) -> [...]`` is the members' mean."""

    def __init__(self, members: Sequence[RewardModel]) -> None:
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.members = nn.ModuleList(members)
        self.window = members[0].window
        self.input_dim = members[0].input_dim

    @torch.jit.export
    def member_scores(self, windows: Tensor) -> Tensor:
        """windows [..., M * 44] -> [k, ...], one row per member."""
        return torch.stack([m(windows) for m in self.members])

    def forward(self, windows: Tensor) -> Tensor:
        return self.member_scores(windows).mean(dim=0)

    def __len__(self) -> int:
        return len(self.members)


@dataclass
class EnsembleResult:
    ensemble: RewardEnsemble
    members: list[TrainResult]
    data_summary: dict[str, int]
    metrics: dict[str, float | int | None]
    """Mean over members of their validation metrics, plus ``members``."""
    labeler_estimates: dict[str, Any] | None = None
    """With a labeler model: each labeler's value averaged over the members (`mean_estimates`)."""


def train_ensemble(
    labels: Sequence[LabelledPair | PreferencePair],
    k: int = 5,
    config: RMTrainConfig | None = None,
    parents: Sequence[RewardModel | Mapping[str, Tensor]] | None = None,
    progress: ProgressFn | None = None,
    checkpoint_dir: str | Path | None = None,
) -> EnsembleResult:
    """Train k members on bootstrap samples of the training labels (member m: seed + m).

    parents: warm starts, one per member (a previous ensemble's members) or a single RM for all.
    progress is called with (steps done over all members, k * max_steps).
    checkpoint_dir: member m keeps its resumable state in ``member-<m>.ckpt`` there.
    """
    config = config or RMTrainConfig()
    if parents is not None and len(parents) not in (1, k):
        raise ValueError(f"need 1 or {k} parents, got {len(parents)}")
    data = prepare_data(labels, config)
    results: list[TrainResult] = []
    for m in range(k):
        cfg = dataclasses.replace(config, seed=config.seed + m)
        rng = np.random.default_rng([config.seed, m, 0xB007])
        n = data.train.num_pairs
        counts = rng.multinomial(n, np.full(n, 1.0 / n))
        train_m = data.train.resample_pairs(counts)
        parent = None if parents is None else parents[m if len(parents) == k else 0]

        def member_progress(cur: int, total: int, m: int = m) -> None:
            if progress is not None:
                progress(m * total + cur, k * total)

        trainer = RewardModelTrainer(train_m, data.val, cfg, init_model(cfg, parent), parent is not None)
        ckpt = None if checkpoint_dir is None else Path(checkpoint_dir) / f"member-{m}.ckpt"
        results.append(trainer.train(member_progress, ckpt))
    ensemble = RewardEnsemble([r.model for r in results]).eval()
    metrics: dict[str, float | int | None] = {"members": k}
    for key in ("val_loss", "val_window_accuracy", "val_pair_accuracy", "val_labeler_loss", "steps"):
        vals = [r.metrics[key] for r in results if r.metrics.get(key) is not None]
        metrics[key] = float(np.mean([float(v) for v in vals])) if vals else None  # type: ignore[arg-type]
    if config.labeler_model == "none":
        metrics.pop("val_labeler_loss")
        estimates = None
    else:
        member_estimates = [r.labeler_estimates for r in results if r.labeler_estimates is not None]
        estimates = mean_estimates(member_estimates, label_counts(data.train))
    summary = {**data.summary, **results[0].data_summary}
    summary.pop("train_windows", None)  # differs per bootstrap sample
    return EnsembleResult(
        ensemble=ensemble, members=results, data_summary=summary, metrics=metrics, labeler_estimates=estimates
    )


@torch.no_grad()
def preference_probabilities(
    model: nn.Module, candidates: Sequence[tuple[Trajectory, Trajectory]], batch: int = 16384
) -> np.ndarray:
    """P_m(a > b) per member and candidate pair: float [k, P] (k = 1 for a single RM).

    ``P_m(a > b) = sigmoid(mean over aligned windows of r_m(w_a) - r_m(w_b))``. A candidate
    shorter than the window gets P = 0.5 from every member.
    """
    pairs = [PreferencePair(i, a, b) for i, (a, b) in enumerate(candidates)]
    ds = build_window_dataset(pairs, int(getattr(model, "window", 8)))
    scorer = model.member_scores if isinstance(model, RewardEnsemble) else (lambda x: model(x)[None])
    device = next(iter(model.parameters())).device
    d_sum: Tensor | None = None
    for lo in range(0, ds.num_windows, batch):
        idx = np.arange(lo, min(lo + batch, ds.num_windows))
        w1, w2 = ds.windows(idx)
        r = scorer(torch.from_numpy(np.concatenate([w1, w2])).to(device)).cpu()  # [k, 2n]
        d = (r[:, : len(idx)] - r[:, len(idx) :]).double()
        part = torch.zeros(d.shape[0], len(pairs), dtype=torch.float64)
        part.index_add_(1, torch.from_numpy(ds.pair_index[idx]), d)
        d_sum = part if d_sum is None else d_sum + part
    k = len(model) if isinstance(model, RewardEnsemble) else 1
    if d_sum is None:
        d_sum = torch.zeros(k, len(pairs), dtype=torch.float64)
    n = torch.from_numpy(np.bincount(ds.pair_index, minlength=len(pairs))).double()
    return torch.sigmoid(d_sum / n.clamp(min=1)).numpy()


def disagreement(ensemble: RewardEnsemble, candidates: Sequence[tuple[Trajectory, Trajectory]]) -> np.ndarray:
    """float [P]: std over members (population, ddof 0) of P_m(a > b) for each candidate pair."""
    return preference_probabilities(ensemble, candidates).std(axis=0)
