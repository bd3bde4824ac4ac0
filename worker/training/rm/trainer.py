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

Validation split by pair: a pair id goes to validation when a salted hash of it falls below
``val_fraction``. The split therefore never depends on which other pairs exist, so as labels
accumulate over iterations a validation pair stays a validation pair, and a warm-started RM has
never trained on any of its parent's validation pairs.

Early stopping (``early_stopping=True``): every ``eval_every`` steps, at the last step, and at
step 0 when warm-started (so the parent's weights compete as the best), the mean
validation loss is computed over all validation windows; a step is "best" when it beats the best
so far by more than ``min_delta``; training stops after ``patience`` evaluations in a row
without a best, and the weights of the best evaluation are returned (restored).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from worker.training.rm.labelers import LabelerModelName, LabelerNoise, label_counts, labelers_of
from worker.training.rm.loss import bradley_terry_loss
from worker.training.rm.model import RewardModel, RewardModelConfig
from worker.training.rm.windows import (
    WINDOW,
    LabelledPair,
    NotSurePolicy,
    PreferencePair,
    WindowDataset,
    build_window_dataset,
    to_preferences,
    window_dim,
)

ProgressFn = Callable[[int, int], None]
"""progress(current, total): steps done so far and the step budget (Celery ``update_state``)."""


@dataclass
class RMTrainConfig:
    """How a reward model is trained; saved as JSON beside every RM."""

    window: int = WINDOW
    """M, control steps per window."""
    lr: float = 1e-3
    """Adam learning rate at step 0."""
    batch_size: int = 4096
    """Window pairs per optimizer step, drawn uniformly with replacement from the training windows."""
    lr_step_size: int = 1000
    """StepLR: the learning rate is multiplied by ``lr_gamma`` every this many steps."""
    lr_gamma: float = 0.5
    """StepLR decay factor."""
    max_steps: int = 50_000
    """Optimizer steps at most (the paper's 50000 "epochs"); early stopping may end sooner."""
    not_sure: NotSurePolicy = "drop"
    """``drop``: leave ``not_sure`` labels out; ``soft``: keep them with target 0.5."""
    val_fraction: float = 0.1
    """Share of pair ids held out for validation (by a salted hash of the pair id)."""
    split_salt: str = "dexprefs-rm-v1"
    """Salt of the split hash; keep it fixed across iterations so validation pairs stay held out."""
    early_stopping: bool = True
    """Stop when the validation loss has not improved for ``patience`` evaluations; keep the best."""
    eval_every: int = 250
    """Steps between validation evaluations."""
    patience: int = 8
    """Evaluations without a new best validation loss before stopping (8 x 250 = 2 LR halvings)."""
    min_delta: float = 1e-4
    """A validation loss counts as a new best only if lower than the best by more than this."""
    eval_batch_size: int = 16384
    """Windows per forward pass during evaluation (memory only, not results)."""
    progress_every: int = 50
    """Steps between progress callbacks."""
    checkpoint_every: int = 500
    """Steps between resumable checkpoints when the trainer is given a checkpoint path (0: never)."""
    seed: int = 0
    """Seeds the initial weights (when not warm-started) and the batch sampling."""
    device: str = "cpu"
    """Torch device for training."""
    labeler_model: LabelerModelName = "none"
    """``none``: Bradley-Terry on window pairs, every label alike; ``mistake``: a flip probability
    eps_u per labeler; ``temperature``: an inverse temperature beta_u per labeler (both learned
    with the RM on whole labels, :mod:`worker.training.rm.labelers`)."""
    labeler_lr: float = 0.05
    """Adam learning rate of the per-labeler parameters at step 0 (same StepLR as ``lr``); higher
    than the RM's because each is one number fitted from a few hundred labels."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RMTrainConfig:
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})

    def save_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True))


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


def split_fraction(pair_id: Hashable, salt: str) -> float:
    """A fixed pseudo-random number in [0, 1) for a pair id (blake2b of salt and str(id))."""
    digest = hashlib.blake2b(f"{salt}:{pair_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") / 2.0**64


def validation_mask(pair_ids: Sequence[Hashable], val_fraction: float, salt: str) -> np.ndarray:
    """bool [len(pair_ids)]: true for entries whose pair id is held out for validation.

    Entries with the same pair id (several labelers) always land on the same side. When the
    hash puts no pair in validation although ``val_fraction > 0`` and there are at least two
    distinct pairs (tiny data sets), the pair with the smallest hash is held out.
    """
    u = np.asarray([split_fraction(p, salt) for p in pair_ids], dtype=np.float64)
    mask = u < val_fraction
    if val_fraction > 0 and not mask.any() and len(set(pair_ids)) >= 2:
        mask = u == u.min()
    return mask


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
    return model.to(config.device)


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
        self.device = torch.device(config.device)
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


@dataclass(frozen=True)
class PreparedData:
    """Labels turned into train / validation windows, split by pair."""

    train: WindowDataset
    val: WindowDataset | None
    summary: dict[str, int]


def prepare_data(labels: Sequence[LabelledPair | PreferencePair], config: RMTrainConfig) -> PreparedData:
    """Labels -> preference pairs (``not_sure`` per config) -> windows -> split by pair id."""
    prefs = to_preferences(labels, config.not_sure)
    ds = build_window_dataset(prefs, config.window)
    val_mask = validation_mask(ds.pair_ids, config.val_fraction, config.split_salt)
    train = ds.subset(~val_mask)
    val = ds.subset(val_mask) if val_mask.any() else None
    summary = {
        "labels": len(labels),
        "not_sure_dropped": len(labels) - len(prefs),
        "pairs": len(set(ds.pair_ids)),
        "windows": ds.num_windows,
    }
    return PreparedData(train=train, val=val, summary=summary)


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
