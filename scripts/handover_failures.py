"""Why a HandOver checkpoint fails: dropped eggs against near misses, on fresh deterministic episodes.

    .venv/bin/python scripts/handover_failures.py CHECKPOINT [EPISODES] [SEED]

Prints the success rate, the share of episodes that end with the egg dropped (below z = 0.2, not
a time-out), how many successes are dropped afterwards, the closest approach to the goal of each
failed episode and the final distance of the successful ones (docs/ppo.md, the success-bonus runs).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sim  # noqa: E402
from worker.training.ppo.checkpoints import load_agent  # noqa: E402


def main() -> None:
    checkpoint = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 256
    seed = int(sys.argv[3]) if len(sys.argv) > 3 else 2027
    torch.set_num_threads(1)
    agent = load_agent(checkpoint)
    env = sim.make("HandOver", num_envs=n, seed=seed)
    obs = env.reset()
    closest = np.full(n, np.inf)
    final = np.zeros(n)
    length = np.full(n, -1)
    success = np.zeros(n, dtype=bool)
    dropped = np.zeros(n, dtype=bool)
    for t in range(2 * int(env.episode_length)):
        goal = env.state.goal_pos[:, 0].copy()  # before the step's auto-reset draws a new one
        obs, _, done, info = env.step(agent.act(obs, deterministic=True))
        pos, _ = env.task.object_pose(info["qpos"])
        d = np.linalg.norm(pos[:, 0] - goal, axis=-1)
        live = length < 0
        closest[live] = np.minimum(closest[live], d[live])
        final[live] = d[live]
        success[live] |= info["success"][live]
        ended = live & done
        length[ended] = t + 1
        dropped[ended] = ~info["truncated"][ended]
        if (length > 0).all():
            break
    failed = ~success
    print(f"success {success.mean():.3f} over {n} episodes (seed {seed})")
    print(f"dropped {dropped.mean():.3f}; dropped after a success {(success & dropped).mean():.3f}")
    print(f"failures {failed.sum()}, of which dropped {dropped[failed].mean() if failed.any() else 0:.3f}")
    if failed.any():
        print("closest approach of failures (cm):", np.round(np.sort(closest[failed]) * 100, 1).tolist())
    if success.any():
        pct = np.percentile(final[success] * 100, [10, 50, 90])
        print("final distance of successes (cm), p10 / p50 / p90:", np.round(pct, 1).tolist())


if __name__ == "__main__":
    main()
