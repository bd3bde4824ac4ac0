"""How a reward model is trained: :class:`RMTrainConfig` (saved as JSON beside every RM) and the
progress callback the trainer reports to."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from worker.training.rm.labelers import LabelerModelName
from worker.training.rm.windows import WINDOW, NotSurePolicy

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
