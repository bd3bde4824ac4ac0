"""RM artifacts: TorchScript, safetensors state dict, config and card, and their loaders.

A directory holds

- ``reward_model.pt``: TorchScript; ``torch.jit.load(path)(windows [..., 352]) -> [...]``
  needs nothing from this project (``.window`` and ``.input_dim`` are attributes on it);
- ``reward_model.safetensors``: the state dict (``members.<i>.`` prefixes for an ensemble);
- ``config.json``: the model shape (window, layout of the 352 inputs, hidden widths, ensemble
  size) and the training config;
- ``card.json``: parent RM, data summary (labels, pairs, windows), metrics, history, versions,
  and with a labeler model its per-labeler estimates under ``labeler_model``.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from worker.training.rm.config import ProgressFn, RMTrainConfig
from worker.training.rm.ensemble import RewardEnsemble, train_ensemble
from worker.training.rm.model import RewardModel, RewardModelConfig
from worker.training.rm.trainer import train_reward_model
from worker.training.rm.windows import LabelledPair, PreferencePair

TORCHSCRIPT_NAME = "reward_model.pt"
SAFETENSORS_NAME = "reward_model.safetensors"
CONFIG_NAME = "config.json"
CARD_NAME = "card.json"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class RMArtifact:
    """Paths of one saved RM."""

    directory: Path
    torchscript: Path
    safetensors: Path
    config: Path
    card: Path


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, int | float | str | bool) or x is None:
        return x
    return str(x)


def save_reward_model(
    model: RewardModel | RewardEnsemble,
    directory: str | Path,
    *,
    train_config: RMTrainConfig | None = None,
    metrics: dict[str, Any] | None = None,
    data_summary: dict[str, Any] | None = None,
    history: list[dict[str, Any]] | None = None,
    parent: str | None = None,
    labeler_estimates: dict[str, Any] | None = None,
) -> RMArtifact:
    """Write the four files of an RM into ``directory`` (created); returns their paths.

    labeler_estimates: a labeler model's learned values (`LabelerNoise.estimates`), saved in the
    card as ``labeler_model``; the card has no such key without them."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    cpu = copy.deepcopy(model).cpu().eval()
    members = list(cpu.members) if isinstance(cpu, RewardEnsemble) else [cpu]
    model_config: RewardModelConfig = members[0].config  # type: ignore[assignment]

    art = RMArtifact(
        directory=out,
        torchscript=out / TORCHSCRIPT_NAME,
        safetensors=out / SAFETENSORS_NAME,
        config=out / CONFIG_NAME,
        card=out / CARD_NAME,
    )
    with warnings.catch_warnings():
        # TorchScript is deprecated in torch 2.13, but it is the format that loads anywhere
        # with a bare ``torch.jit.load`` (README.md, REST contract); revisit when torch drops it.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.script(cpu).save(str(art.torchscript))
    state = {k: v.contiguous() for k, v in cpu.state_dict().items()}
    save_file(state, str(art.safetensors), metadata={"format": "pt", "ensemble_size": str(len(members))})
    config = {
        "format_version": FORMAT_VERSION,
        "model": model_config.to_dict(),
        "ensemble_size": len(members) if isinstance(cpu, RewardEnsemble) else None,
        "output": "r_HF in [-1, 1] per window; per-step reward = mean over hands of the window ending at t",
        "train": train_config.to_dict() if train_config is not None else None,
    }
    art.config.write_text(json.dumps(_json_safe(config), indent=2, sort_keys=True))
    card = {
        "parent": parent,
        "data_summary": data_summary or {},
        "metrics": metrics or {},
        "history": history or [],
        "created_unix": time.time(),
        "torch_version": torch.__version__,
    }
    if labeler_estimates is not None:
        card["labeler_model"] = labeler_estimates
    art.card.write_text(json.dumps(_json_safe(card), indent=2, sort_keys=True))
    return art


def _directory(path: str | Path) -> Path:
    p = Path(path)
    return p if p.is_dir() else p.parent


def load_reward_model(path: str | Path, device: str | torch.device = "cpu") -> RewardModel | RewardEnsemble:
    """An eager RM (or ensemble) from a saved directory's safetensors and config.json."""
    d = _directory(path)
    config = json.loads((d / CONFIG_NAME).read_text())
    model_config = RewardModelConfig.from_dict(config["model"])
    size = config.get("ensemble_size")
    model: nn.Module = (
        RewardModel(model_config)
        if size is None
        else RewardEnsemble([RewardModel(model_config) for _ in range(int(size))])
    )
    model.load_state_dict(load_file(str(d / SAFETENSORS_NAME)))
    return model.to(device).eval()  # type: ignore[return-value]


def load_torchscript(path: str | Path, device: str | torch.device = "cpu") -> torch.jit.ScriptModule:
    """The TorchScript RM of a saved directory (or the ``.pt`` file itself)."""
    p = Path(path)
    file = p / TORCHSCRIPT_NAME if p.is_dir() else p
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.load(str(file), map_location=device).eval()


def read_card(path: str | Path) -> dict[str, Any]:
    """card.json of a saved RM: parent, data summary, metrics, history."""
    return json.loads((_directory(path) / CARD_NAME).read_text())


@dataclass(frozen=True)
class TrainedArtifact:
    """What :func:`train_and_save` produced: the files and the run's numbers."""

    artifact: RMArtifact
    metrics: dict[str, Any]
    data_summary: dict[str, Any]
    labeler_estimates: dict[str, Any] | None = None
    """The labeler model's per-labeler values, as in the card; None for ``labeler_model = none``."""


def train_and_save(
    labels: Sequence[LabelledPair | PreferencePair],
    directory: str | Path,
    config: RMTrainConfig | None = None,
    *,
    parent_dir: str | Path | None = None,
    parent_id: str | None = None,
    ensemble_size: int = 1,
    progress: ProgressFn | None = None,
) -> TrainedArtifact:
    """One RM training job end to end, for a thin Celery task: all labels so far in, files out.

    Run it again with the same arguments after a kill and it resumes from the last checkpoint
    under ``directory/checkpoints`` (every ``config.checkpoint_every`` steps).

    parent_dir: the previous RM's directory to warm-start from (an ensemble parent warm-starts
    member by member, a single RM parent warm-starts every member). ``ensemble_size > 1`` trains
    a bootstrap ensemble.
    """
    config = config or RMTrainConfig()
    parent = load_reward_model(parent_dir) if parent_dir is not None else None
    work = Path(directory) / "checkpoints"  # resumable state; removed once the RM is saved
    work.mkdir(parents=True, exist_ok=True)
    if ensemble_size > 1:
        parents = (
            None
            if parent is None
            else list(parent.members if isinstance(parent, RewardEnsemble) else [parent])
        )
        ens = train_ensemble(labels, ensemble_size, config, parents, progress, work)  # type: ignore[arg-type]
        model: RewardModel | RewardEnsemble = ens.ensemble
        metrics, summary, history = ens.metrics, ens.data_summary, ens.members[0].history
        estimates = ens.labeler_estimates
    else:
        if isinstance(parent, RewardEnsemble):
            raise ValueError("a single RM cannot warm-start from an ensemble; pass ensemble_size")
        res = train_reward_model(labels, config, parent, progress, work / "rm.ckpt")
        model, metrics, summary, history = res.model, res.metrics, res.data_summary, res.history
        estimates = res.labeler_estimates
    art = save_reward_model(
        model,
        directory,
        train_config=config,
        metrics=metrics,
        data_summary=summary,
        history=history,
        parent=parent_id,
        labeler_estimates=estimates,
    )
    shutil.rmtree(work, ignore_errors=True)
    return TrainedArtifact(
        artifact=art, metrics=dict(metrics), data_summary=dict(summary), labeler_estimates=estimates
    )
