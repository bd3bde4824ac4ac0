"""Checkpoints: weights (with the normaliser) as safetensors, optimiser state, config and progress.

Layout of one checkpoint, written to a temporary folder and renamed into place so a killed process
never leaves a half-written one:

    <run_dir>/checkpoints/iter_000050/
        model.safetensors   Agent.state_dict(): actor, critic, log_std, obs_norm.{mean,var,count}
        optimizer.pt        {"optimizer": Adam state_dict, "torch_rng": ..., "minibatch_rng": ...}
        config.json         PPOConfig.to_dict()
        state.json          {"iteration", "global_step", "lr", "obs_dim", "act_dim", ...}
        eval.json           written later by the evaluation: {"success_rate", "kept", ...}
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from worker.training.ppo.config import PPOConfig
from worker.training.ppo.networks import Agent, agent_from_config

MODEL_FILE = "model.safetensors"
OPTIM_FILE = "optimizer.pt"
CONFIG_FILE = "config.json"
STATE_FILE = "state.json"
EVAL_FILE = "eval.json"


@dataclass
class Checkpoint:
    """A loaded checkpoint. `optim` is the `optimizer.pt` bundle (may be empty for weights-only use)."""

    path: Path
    agent: Agent
    config: PPOConfig
    state: dict[str, Any]
    optim: dict[str, Any]

    @property
    def iteration(self) -> int:
        return int(self.state["iteration"])


def checkpoint_dir(run_dir: str | Path, iteration: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"iter_{iteration:06d}"


def save_checkpoint(
    run_dir: str | Path,
    iteration: int,
    agent: Agent,
    config: PPOConfig,
    state: dict[str, Any],
    optim: dict[str, Any] | None = None,
) -> Path:
    """Write checkpoint `iteration` atomically and return its folder."""
    final = checkpoint_dir(run_dir, iteration)
    final.parent.mkdir(parents=True, exist_ok=True)
    for stale in final.parent.glob(f".tmp_{final.name}_*"):  # left by a process killed mid-write
        shutil.rmtree(stale, ignore_errors=True)
    tmp = final.with_name(f".tmp_{final.name}_{os.getpid()}")
    tmp.mkdir()
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in agent.state_dict().items()}
    save_file(tensors, str(tmp / MODEL_FILE))
    torch.save(optim or {}, tmp / OPTIM_FILE)
    config.save_json(tmp / CONFIG_FILE)
    full_state = {"iteration": iteration, "obs_dim": agent.obs_dim, "act_dim": agent.act_dim, **state}
    (tmp / STATE_FILE).write_text(json.dumps(full_state, indent=2, sort_keys=True))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Complete checkpoint folders of a run, oldest first."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted(p for p in root.glob("iter_*") if (p / STATE_FILE).is_file() and (p / MODEL_FILE).is_file())


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def load_checkpoint(path: str | Path, with_optimizer: bool = True) -> Checkpoint:
    """Rebuild the agent from `config.json` + `state.json` and load its weights (and optimiser bundle)."""
    path = Path(path)
    config = PPOConfig.load_json(path / CONFIG_FILE)
    state = json.loads((path / STATE_FILE).read_text())
    agent = agent_from_config(config, int(state["obs_dim"]), int(state["act_dim"]))
    agent.load_state_dict(load_file(str(path / MODEL_FILE)))
    optim: dict[str, Any] = {}
    if with_optimizer and (path / OPTIM_FILE).is_file():
        # On the CPU, whatever device saved it: Adam's load_state_dict moves its state to the
        # parameters' device, and the RNG states are CPU tensors.
        optim = torch.load(path / OPTIM_FILE, map_location="cpu", weights_only=True)
    return Checkpoint(path=path, agent=agent, config=config, state=state, optim=optim)


def load_agent(path: str | Path) -> Agent:
    """Weights only, in eval mode: for evaluation, trajectory collection and the set S of Alg. 1."""
    agent = load_checkpoint(path, with_optimizer=False).agent
    agent.eval()
    return agent


def write_eval(path: str | Path, result: dict[str, Any]) -> None:
    (Path(path) / EVAL_FILE).write_text(json.dumps(result, indent=2, sort_keys=True))


def read_eval(path: str | Path) -> dict[str, Any] | None:
    f = Path(path) / EVAL_FILE
    return json.loads(f.read_text()) if f.is_file() else None


def kept_checkpoints(run_dir: str | Path) -> list[Path]:
    """Checkpoints whose `eval.json` says `kept` (success rate >= threshold), oldest first."""
    return [p for p in list_checkpoints(run_dir) if (read_eval(p) or {}).get("kept") is True]
