"""The metrics row that `train_policy` emits once per iteration, and the episode window it reads.

Episode statistics are over the last `EPISODE_WINDOW` finished episodes (None before the first);
the rollout, update and timing values are this iteration's. `train_policy`'s docstring lists
the keys and what `kl` and `lr` mean.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from worker.training.ppo.buffer import RolloutBuffer
from worker.training.ppo.config import PPOConfig

EPISODE_WINDOW = 100
"""Episode statistics in the metrics are over the last 100 finished episodes (as Bi-DexHands)."""


def _mean_or_none(xs: Sequence[float]) -> float | None:
    return float(np.mean(xs)) if len(xs) else None


def _window() -> deque[Any]:
    return deque(maxlen=EPISODE_WINDOW)


@dataclass
class EpisodeWindow:
    """The last `EPISODE_WINDOW` finished episodes: task return, shaped return, length, success."""

    returns: deque[float] = field(default_factory=_window)
    shaped: deque[float] = field(default_factory=_window)
    lengths: deque[int] = field(default_factory=_window)
    successes: deque[float] = field(default_factory=_window)

    def add(self, task_return: float, shaped_return: float, length: int, success: float) -> None:
        self.returns.append(task_return)
        self.shaped.append(shaped_return)
        self.lengths.append(length)
        self.successes.append(success)

    def means(self) -> dict[str, float | None]:
        return {
            "episode_return": _mean_or_none(self.returns),
            "episode_shaped_return": _mean_or_none(self.shaped),
            "episode_length": _mean_or_none(self.lengths),
            "success_rate": _mean_or_none(self.successes),
        }


def metrics_row(
    cfg: PPOConfig,
    *,
    iteration: int,
    global_step: int,
    n_finished: int,
    buf: RolloutBuffer,
    episodes: EpisodeWindow,
    episodes_finished: int,
    stats: Mapping[str, Sequence[float]],
    lr: float,
    action_std: float,
    reward_terms: Mapping[str, Sequence[float]],
    t0: float,
    t_collect: float,
    t_update: float,
) -> dict[str, Any]:
    """One iteration's row. `stats` holds the per-minibatch values under kl, lr, pg, v, ent, div
    and clipfrac; `reward_terms` the reward transform's per-step stats, averaged here and added
    after PPO's own keys (a term named like one of them is left out); t0, t_collect and t_update
    are `time.perf_counter()` at the iteration's start, after collection and after the update."""
    N, T = buf.num_envs, buf.num_steps
    row: dict[str, Any] = {
        "iteration": iteration,
        "total_iterations": cfg.total_iterations,
        "global_step": global_step,
        "variant": cfg.variant,
        "n_finished": n_finished,
        "task_reward": buf.task_rewards.mean().item(),
        "shaped_reward": buf.rewards.mean().item(),
        **episodes.means(),
        "episodes_finished": episodes_finished,
        "kl": float(np.mean(stats["kl"])),
        "kl_max": float(np.max(stats["kl"])),
        "lr": lr,
        "lr_mean": float(np.mean(stats["lr"])),
        "pg_loss": float(np.mean(stats["pg"])),
        "v_loss": float(np.mean(stats["v"])),
        "entropy": float(np.mean(stats["ent"])),
        "diversity_loss": float(np.mean(stats["div"])),
        "clip_fraction": float(np.mean(stats["clipfrac"])),
        "action_std": action_std,
        "collect_s": t_collect - t0,
        "update_s": t_update - t_collect,
        "iteration_s": t_update - t0,
        "env_steps_per_s": N * T / max(t_update - t0, 1e-9),
    }
    row.update({k: float(np.mean(v)) for k, v in reward_terms.items() if k not in row})
    return row
