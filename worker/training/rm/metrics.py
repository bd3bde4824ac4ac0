"""Loss and accuracies of a reward model on a window dataset: the validation numbers early stopping
watches, and the same numbers on any held-out set."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from worker.training.rm.labelers import LabelerNoise
from worker.training.rm.loss import bradley_terry_loss
from worker.training.rm.windows import WindowDataset


def _batched_scores(model: torch.nn.Module, ds: WindowDataset, batch: int, device: torch.device) -> Tensor:
    """Scores of every window pair of ``ds``: [N, 2] (preferred, other), no grad."""
    out = []
    with torch.no_grad():
        for lo in range(0, ds.num_windows, batch):
            w1, w2 = ds.windows(np.arange(lo, min(lo + batch, ds.num_windows)))
            x = torch.from_numpy(np.concatenate([w1, w2])).to(device)
            r = model(x)
            out.append(torch.stack([r[: len(w1)], r[len(w1) :]], dim=1).cpu())
    return torch.cat(out) if out else torch.zeros(0, 2)


def evaluate(
    model: torch.nn.Module,
    ds: WindowDataset,
    batch: int = 16384,
    device: str | torch.device = "cpu",
    noise: LabelerNoise | None = None,
) -> dict[str, float]:
    """Loss and accuracies of ``model`` on ``ds``.

    loss: mean Bradley-Terry loss over all window pairs (soft targets included).
    window_accuracy: share of decisive window pairs with r(preferred) > r(other).
    pair_accuracy: share of decisive pairs whose preferred trajectory has the higher mean
    window score over their aligned windows, the pair-level prediction.
    labeler_loss (only with ``noise``): mean negative log-likelihood of the labels with windows
    under that labeler model, each label's delta its summed window differences.
    """
    if ds.num_windows == 0:
        empty = {"loss": math.nan, "window_accuracy": math.nan, "pair_accuracy": math.nan}
        return empty | ({"labeler_loss": math.nan} if noise is not None else {})
    was_training = model.training
    model.eval()
    r = _batched_scores(model, ds, batch, torch.device(device))
    model.train(was_training)
    target = torch.from_numpy(ds.target)
    loss = float(bradley_terry_loss(r[:, 0], r[:, 1], target))
    d = (r[:, 0] - r[:, 1]).numpy().astype(np.float64)
    decisive = ds.target != 0.5
    window_acc = float(np.mean(d[decisive] > 0)) if decisive.any() else math.nan
    n = np.bincount(ds.pair_index, minlength=ds.num_pairs)
    pair_d = np.bincount(ds.pair_index, weights=d, minlength=ds.num_pairs) / np.maximum(n, 1)
    pair_ok = (n > 0) & (ds.pair_target != 0.5)
    pair_acc = float(np.mean(pair_d[pair_ok] > 0)) if pair_ok.any() else math.nan
    out = {"loss": loss, "window_accuracy": window_acc, "pair_accuracy": pair_acc}
    if noise is not None:
        used = np.flatnonzero(n > 0)
        delta = torch.from_numpy(np.bincount(ds.pair_index, weights=d, minlength=ds.num_pairs)[used])
        on = noise.raw.device
        with torch.no_grad():
            out["labeler_loss"] = float(
                noise.loss(
                    delta.float().to(on),
                    noise.indices([ds.pair_labelers[j] for j in used]),
                    torch.from_numpy(ds.pair_target[used]).to(on),
                )
            )
    return out
