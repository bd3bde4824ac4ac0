"""PPO-free policy search: the cross-entropy method over smooth open-loop action plans.

    .venv/bin/python scripts/cem_search.py [TASK] [ITERATIONS] [POPULATION]

Shows a task is solvable in principle without any learning (the search table of docs/sim.md). A plan drives, per hand, the free base
(x, y, z, roll, pitch), the two wrist joints and one shared curl for the other 18 finger targets,
each as ``knots`` values in [-1, 1] interpolated linearly over the episode. A population of plans
runs as one batch of `sim.make` environments; the elites' mean and spread seed the next round.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.registry import make  # noqa: E402


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy search settings."""

    iterations: int = 8
    """Rounds of sample, evaluate, refit."""
    population: int = 64
    """Plans per round (= parallel environments)."""
    elites: int = 8
    """Best plans whose statistics seed the next round."""
    knots: int = 6
    """Values per controlled action group, spread evenly over the episode."""
    init_std: float = 1.0
    """Initial spread of the plan parameters (before tanh)."""
    min_std: float = 0.05
    """Floor on the spread, so that the search keeps exploring."""
    seed: int = 0
    """Seeds both the plan sampling and the environments."""


@dataclass
class CEMResult:
    """Per-round statistics and the final mean plan."""

    mean_return: list[float] = field(default_factory=list)
    best_return: list[float] = field(default_factory=list)
    success_rate: list[float] = field(default_factory=list)
    plan: NDArray[np.float64] | None = None
    """``[episode_length, act_dim]`` actions of the final mean parameters."""


def action_groups(act_dim: int, n_hands: int) -> list[NDArray[np.int64]]:
    """Action columns that share one plan value: base axes and wrist joints alone, other fingers together."""
    per = act_dim // n_hands
    free = per == 26
    off = 6 if free else 0
    groups: list[NDArray[np.int64]] = []
    for h in range(n_hands):
        base = h * per
        if free:
            groups += [np.array([base + k]) for k in range(5)]
        groups += [np.array([base + off]), np.array([base + off + 1])]
        groups.append(np.arange(base + off + 2, base + per))
    return groups


def plan_actions(
    theta: NDArray[np.float64], groups: list[NDArray[np.int64]], act_dim: int, steps: int
) -> NDArray[np.float64]:
    """Plans ``theta [M, len(groups) * knots]`` -> actions ``[steps, M, act_dim]`` in [-1, 1]."""
    m = theta.shape[0]
    knots = theta.shape[1] // len(groups)
    t = np.linspace(0.0, knots - 1.0, steps)
    i0 = np.clip(np.floor(t).astype(int), 0, knots - 2)
    w = (t - i0)[:, None]
    out = np.zeros((steps, m, act_dim))
    for g, cols in enumerate(groups):
        kn = np.tanh(theta[:, g * knots : (g + 1) * knots])  # [M, knots]
        values = (1.0 - w) * kn[:, i0].T + w * kn[:, i0 + 1].T  # [steps, M]
        out[:, :, cols] = values[:, :, None]
    return out


def cem_search(task: str, config: CEMConfig | None = None) -> CEMResult:
    """Run the cross-entropy method on ``task``; returns per-round mean/best return and success rate."""
    cfg = config or CEMConfig()
    env = make(task, num_envs=cfg.population, seed=cfg.seed)
    try:
        groups = action_groups(env.act_dim, env.n_hands)
        steps = env.episode_length
        rng = np.random.default_rng(cfg.seed)
        mu = np.zeros(len(groups) * cfg.knots)
        sd = np.full_like(mu, cfg.init_std)
        result = CEMResult()
        for _ in range(cfg.iterations):
            theta = mu + sd * rng.standard_normal((cfg.population, mu.size))
            actions = plan_actions(theta, groups, env.act_dim, steps)
            env.reset(seed=cfg.seed)
            ret = np.zeros(cfg.population)
            success = np.zeros(cfg.population, dtype=bool)
            alive = np.ones(cfg.population, dtype=bool)
            for t in range(steps):
                _, reward, done, info = env.step(actions[t])
                ret += reward * alive
                success |= info["success"] & alive
                alive &= ~done
            elite = np.argsort(-ret)[: cfg.elites]
            mu = theta[elite].mean(axis=0)
            sd = theta[elite].std(axis=0) + cfg.min_std
            result.mean_return.append(float(ret.mean()))
            result.best_return.append(float(ret.max()))
            result.success_rate.append(float(success.mean()))
        result.plan = plan_actions(mu[None], groups, env.act_dim, steps)[:, 0]
        return result
    finally:
        env.close()


def main() -> None:
    """``scripts/cem_search.py TASK [ITERATIONS] [POPULATION]``: print one line per round."""
    task = sys.argv[1] if len(sys.argv) > 1 else "CatchUnderarm"
    iterations = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    population = int(sys.argv[3]) if len(sys.argv) > 3 else 64
    result = cem_search(task, CEMConfig(iterations=iterations, population=population))
    rounds = zip(result.mean_return, result.best_return, result.success_rate, strict=True)
    for k, (mean, best, success) in enumerate(rounds):
        print(f"{task} round {k}: mean return {mean:.2f}, best {best:.2f}, success {success:.2f}")
    print(
        f"{task}: mean return {result.mean_return[0]:.2f} -> {result.mean_return[-1]:.2f}, "
        f"best {max(result.best_return):.2f}, highest success rate {max(result.success_rate):.2f}"
    )


if __name__ == "__main__":
    main()
