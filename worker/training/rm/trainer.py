"""Reward-model training (docs/reward_model.md; the paper's "Models and RM Training").

Adam lr 1e-3, batch 4096 window pairs drawn uniformly with replacement, StepLR(1000, 0.5),
``max_steps`` optimizer steps (the paper's "50000 epochs" are steps), Bradley-Terry loss.

With a labeler model (``labeler_model`` ``mistake`` or ``temperature``, see
:mod:`worker.training.rm.labelers`) the unit of the loss is a label instead of a window pair:
each step draws ``batch_size / (mean windows per training label)`` labels uniformly with
replacement (so a step scores about as many windows), sums each one's window differences into
its return difference, and takes the labeler model's likelihood of it; the per-labeler
parameters train jointly, at ``labeler_lr``, on the same LR schedule. Early stopping then
watches that model's validation loss (``val_labeler_loss``).

Validation split by pair (a salted hash of the pair id, stable as labels accumulate):
:mod:`worker.training.rm.training_data`. The settings are :class:`RMTrainConfig`
(:mod:`worker.training.rm.config`); the validation metrics :func:`evaluate`
(:mod:`worker.training.rm.metrics`). Their names are importable from here too.

Early stopping (``early_stopping=True``): every ``eval_every`` steps, at the last step, and at
step 0 when warm-started (so the parent's weights compete as the best), the mean
validation loss is computed over all validation windows; a step is "best" when it beats the best
so far by more than ``min_delta``; training stops after ``patience`` evaluations in a row
without a best, and the weights of the best evaluation are returned (restored).
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from worker.training.devices import torch_device
from worker.training.rm.config import ProgressFn, RMTrainConfig
from worker.training.rm.labelers import LabelerNoise, label_counts, labelers_of
from worker.training.rm.loss import bradley_terry_loss
from worker.training.rm.metrics import evaluate
from worker.training.rm.model import RewardModel, RewardModelConfig
from worker.training.rm.training_data import PreparedData, prepare_data, split_fraction, validation_mask
from worker.training.rm.windows import LabelledPair, PreferencePair, WindowDataset, window_dim

__all__ = [
    "PreparedData",
    "ProgressFn",
    "RMTrainConfig",
    "RewardModelTrainer",
    "TrainResult",
    "evaluate",
    "init_model",
    "load_parent",
    "prepare_data",
    "split_fraction",
    "train_reward_model",
    "validation_mask",
]


@dataclass
class TrainResult:
    """What one training run produced."""

    model: RewardModel
    config: RMTrainConfig
    metrics: dict[str, float | int | None]
    """Validation metrics of the returned weights, steps done, timing."""
    history: list[dict[str, float]]
    """One row per evaluation: step, lr, train_loss, val_loss, val accuracies."""
    data_summary: dict[str, int]
    """labels, not_sure dropped, pairs and windows in train / validation."""
    val_pair_ids: list[Hashable] = field(default_factory=list)
    labeler_estimates: dict[str, Any] | None = None
    """The labeler model's learned value per labeler (`LabelerNoise.estimates`); None for ``none``."""


def load_parent(model: RewardModel, parent: RewardModel | Mapping[str, Tensor]) -> None:
    """Warm start: copy a parent RM's weights (same architecture) into ``model``."""
    state = parent.state_dict() if isinstance(parent, torch.nn.Module) else parent
    model.load_state_dict(dict(state))


def init_model(
    config: RMTrainConfig, parent: RewardModel | Mapping[str, Tensor] | None = None
) -> RewardModel:
    """A fresh RM seeded by ``config.seed`` (global RNG untouched), or a copy of ``parent``."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = RewardModel(RewardModelConfig(window=config.window))
    if parent is not None:
        load_parent(model, parent)
    return model.to(torch_device(config.device))


class RewardModelTrainer:
    """Trains one RM on prepared window data; see the module docstring for the rules."""

    def __init__(
        self,
        train: WindowDataset,
        val: WindowDataset | None,
        config: RMTrainConfig,
        model: RewardModel | None = None,
        warm_started: bool = False,
    ) -> None:
        """``warm_started``: ``model`` holds a parent's weights; they are evaluated at step 0 and
        compete as the best weights, so early stopping never returns worse than the parent."""
        if train.num_windows == 0:
            raise ValueError("no training windows: every pair is shorter than the window or was dropped")
        assert train.window == config.window, (train.window, config.window)
        self.config = config
        self.device = torch_device(config.device)
        self.model = model if model is not None else init_model(config)
        self.warm_started = warm_started
        self.train_ds = train
        self.val_ds = val if val is not None and val.num_windows > 0 else None
        self._frames = torch.from_numpy(train.frames).to(self.device)
        self._s1 = torch.from_numpy(train.start_preferred).to(self.device)
        self._s2 = torch.from_numpy(train.start_other).to(self.device)
        self._target = torch.from_numpy(train.target).to(self.device)
        self._soft = bool((train.target != 1.0).any())
        self._offsets = torch.arange(config.window, device=self.device)
        self.noise: LabelerNoise | None = None
        if config.labeler_model != "none":
            # Validation labelers get parameters too, so that the validation likelihood exists;
            # one seen only there keeps its initial value.
            self.noise = LabelerNoise(config.labeler_model, labelers_of(train, self.val_ds)).to(self.device)
            windows_per_pair = np.bincount(train.pair_index, minlength=train.num_pairs)
            usable = np.flatnonzero(windows_per_pair > 0)
            first = np.cumsum(windows_per_pair) - windows_per_pair
            self._usable_pairs = torch.from_numpy(usable).to(self.device)
            self._pair_first = torch.from_numpy(first).to(self.device)  # into _window_order
            self._pair_windows = torch.from_numpy(windows_per_pair).to(self.device)
            self._window_order = torch.from_numpy(np.argsort(train.pair_index, kind="stable")).to(self.device)
            self._pair_target = torch.from_numpy(train.pair_target).to(self.device)
            self._pair_labeler = self.noise.indices(train.pair_labelers)
            self.labels_per_step = max(1, round(config.batch_size / float(windows_per_pair[usable].mean())))

    def _batch(self, idx: Tensor) -> tuple[Tensor, Tensor]:
        """Windows of sample ids idx [B]: preferred and other stacked, [2B, M * 44]."""
        rows = torch.cat([self._s1[idx], self._s2[idx]])[:, None] + self._offsets  # [2B, M]
        x = self._frames[rows].reshape(rows.shape[0], window_dim(self.config.window))
        return x, self._target[idx]

    def _label_loss(self, gen: torch.Generator) -> Tensor:
        """One step's labeler-model loss: `labels_per_step` labels drawn uniformly with replacement,
        each scored on all of its windows."""
        assert self.noise is not None
        draw = torch.randint(
            len(self._usable_pairs), (self.labels_per_step,), generator=gen, device=self.device
        )
        pairs = self._usable_pairs[draw]
        counts = self._pair_windows[pairs]
        total = int(counts.sum())
        label_of_window = torch.repeat_interleave(torch.arange(len(pairs), device=self.device), counts)
        offset = torch.arange(total, device=self.device) - torch.repeat_interleave(
            torch.cumsum(counts, 0) - counts, counts
        )
        idx = self._window_order[self._pair_first[pairs][label_of_window] + offset]
        x, _ = self._batch(idx)
        r = self.model(x)
        delta = torch.zeros(len(pairs), device=self.device, dtype=r.dtype).index_add(
            0, label_of_window, r[:total] - r[total:]
        )
        target = self._pair_target[pairs] if self._soft else None
        return self.noise.loss(delta, self._pair_labeler[pairs], target)

    def train(self, progress: ProgressFn | None = None, checkpoint: str | Path | None = None) -> TrainResult:
        """Run to ``max_steps`` or an early stop.

        checkpoint: a file for resumable state (weights, optimizer, LR schedule, sampler RNG,
        history, early-stopping state), written atomically every ``checkpoint_every`` steps. If
        it exists at the start, training resumes from it and ends exactly as an uninterrupted
        run would. Delete it once the artifact is saved.
        """
        cfg = self.config
        model = self.model
        model.train()
        noise = self.noise
        if noise is None:
            opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        else:
            groups: list[dict[str, Any]] = [
                {"params": model.parameters()},
                {"params": noise.parameters(), "lr": cfg.labeler_lr},
            ]
            opt = torch.optim.Adam(groups, lr=cfg.lr)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.lr_step_size, gamma=cfg.lr_gamma)
        gen = torch.Generator(device=self.device).manual_seed(cfg.seed)
        n, b = self.train_ds.num_windows, cfg.batch_size

        history: list[dict[str, float]] = []
        best_loss, best_step, best_state, bad = math.inf, 0, None, 0
        best_eval: dict[str, float] = {}  # the evaluation of the weights returned
        best_noise: dict[str, Tensor] | None = None  # the labeler parameters that go with best_state
        run_loss, run_count = torch.zeros((), device=self.device), 0

        def eval_now(step: int) -> bool:
            """Record an evaluation; True when early stopping says stop."""
            nonlocal best_loss, best_step, best_state, bad, best_eval, best_noise, run_loss, run_count
            row: dict[str, float] = {"step": step, "lr": opt.param_groups[0]["lr"]}
            row["train_loss"] = float(run_loss) / run_count if run_count else math.nan
            run_loss, run_count = torch.zeros((), device=self.device), 0
            if self.val_ds is None:
                history.append(row)
                return False
            ev = evaluate(model, self.val_ds, cfg.eval_batch_size, self.device, noise)
            row.update({f"val_{k}": v for k, v in ev.items()})
            history.append(row)
            watched = ev["loss"] if noise is None else ev["labeler_loss"]
            if watched < best_loss - cfg.min_delta:
                best_loss, best_step, bad, best_eval = watched, step, 0, ev
                best_state = copy.deepcopy(model.state_dict())
                best_noise = copy.deepcopy(noise.state_dict()) if noise is not None else None
            else:
                bad += 1
            return cfg.early_stopping and bad >= cfg.patience

        def save_checkpoint(step: int) -> None:
            assert checkpoint is not None
            state = {
                "step": step,
                "config": cfg.to_dict(),
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "generator": gen.get_state(),
                "history": history,
                "early_stopping": (best_loss, best_step, best_state, bad, best_eval),
                "running": (run_loss, run_count),
            }
            if noise is not None:
                state["labeler_noise"] = (noise.state_dict(), best_noise)
            tmp = Path(checkpoint).with_suffix(".tmp")
            torch.save(state, tmp)
            os.replace(tmp, checkpoint)  # a kill mid-write leaves the previous checkpoint

        step = 0
        stopped_early = False
        t0 = time.perf_counter()
        if checkpoint is not None and Path(checkpoint).exists():
            state = torch.load(checkpoint, map_location=self.device, weights_only=False)
            # Through from_dict, so a checkpoint written before a config field existed matches
            # a config that keeps that field's default.
            if RMTrainConfig.from_dict(state["config"]).to_dict() != cfg.to_dict():
                raise ValueError(f"checkpoint {checkpoint} was written with another config")
            step = int(state["step"])
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["scheduler"])
            gen.set_state(state["generator"])
            history = state["history"]
            best_loss, best_step, best_state, bad, best_eval = state["early_stopping"]
            run_loss, run_count = state["running"]
            if noise is not None:
                noise_state, best_noise = state["labeler_noise"]
                noise.load_state_dict(noise_state)
            stopped_early = cfg.early_stopping and bad >= cfg.patience
        elif self.warm_started or cfg.max_steps == 0:
            stopped_early = eval_now(0)
        while step < cfg.max_steps and not stopped_early:
            step += 1
            if noise is None:
                idx = torch.randint(n, (b,), generator=gen, device=self.device)
                x, target = self._batch(idx)
                r = model(x)
                loss = bradley_terry_loss(r[:b], r[b:], target if self._soft else None)
            else:
                loss = self._label_loss(gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            run_loss += loss.detach()
            run_count += 1
            if step % cfg.eval_every == 0 or step == cfg.max_steps:
                stopped_early = eval_now(step)
            if checkpoint is not None and cfg.checkpoint_every > 0 and step % cfg.checkpoint_every == 0:
                save_checkpoint(step)
            if progress is not None and step % cfg.progress_every == 0 and step < cfg.max_steps:
                progress(step, cfg.max_steps)
        wall = time.perf_counter() - t0
        if cfg.early_stopping and best_state is not None:
            model.load_state_dict(best_state)
            if noise is not None and best_noise is not None:
                noise.load_state_dict(best_noise)
        elif history:
            best_step, best_eval = step, {k[4:]: v for k, v in history[-1].items() if k.startswith("val_")}
        model.eval()
        if progress is not None:
            progress(cfg.max_steps, cfg.max_steps)

        metrics: dict[str, float | int | None] = {
            "steps": step,
            "best_step": best_step,
            "stopped_early": int(stopped_early),
            "train_seconds": wall,
            "steps_per_second": step / wall if wall > 0 else math.nan,
            "final_train_loss": history[-1]["train_loss"] if history else math.nan,
        }
        reported = ["loss", "window_accuracy", "pair_accuracy"] + (
            ["labeler_loss"] if noise is not None else []
        )
        for k in reported:
            metrics[f"val_{k}"] = best_eval.get(k) if best_eval else None
        summary = {
            "train_pairs": self.train_ds.num_pairs,
            "train_decisive_pairs": self.train_ds.summary()["decisive_pairs"],
            "train_windows": self.train_ds.num_windows,
            "val_pairs": self.val_ds.num_pairs if self.val_ds else 0,
            "val_decisive_pairs": self.val_ds.summary()["decisive_pairs"] if self.val_ds else 0,
            "val_windows": self.val_ds.num_windows if self.val_ds else 0,
        }
        return TrainResult(
            model=model,
            config=cfg,
            metrics=metrics,
            history=history,
            data_summary=summary,
            val_pair_ids=list(self.val_ds.pair_ids) if self.val_ds else [],
            labeler_estimates=noise.estimates(label_counts(self.train_ds)) if noise is not None else None,
        )


def train_reward_model(
    labels: Sequence[LabelledPair | PreferencePair],
    config: RMTrainConfig | None = None,
    parent: RewardModel | Mapping[str, Tensor] | None = None,
    progress: ProgressFn | None = None,
    checkpoint: str | Path | None = None,
) -> TrainResult:
    """Train an RM on all ``labels`` so far, warm-started from ``parent`` when given.

    checkpoint: resumable state file, see :meth:`RewardModelTrainer.train`."""
    config = config or RMTrainConfig()
    data = prepare_data(labels, config)
    trainer = RewardModelTrainer(
        data.train, data.val, config, init_model(config, parent), warm_started=parent is not None
    )
    result = trainer.train(progress, checkpoint)
    result.data_summary = {**data.summary, **result.data_summary}
    return result
