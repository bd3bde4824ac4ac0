"""Fine-tuning with a smoothness RM makes a HandOver policy less jerky: than the same PPO without
it (eq. rm_obj1), and than the policy it started from (eq. rm_obj2, the RM-only objective); the
reward-engineering baseline, on the same start, spends less actuator effort than task-only PPO.

End to end on the real sim, tiny budgets, everything seeded:

1. RM: trained on synthetic labels where lower joint jerk wins (`jerk_labels`), so what the RM
   calls "human-like" is known: smooth.
2. Original: PPO on the task reward for `ORIGINAL_ITERATIONS`.
3. From the original's last checkpoint, four fine-tunes with the same budget, seed and config:
   variant `rm` (eq. rm_obj1, r_task + alpha * c * r_HF), the control `task` (r_task only,
   i.e. just more PPO), which separates "the RM did it" from "more training did it",
   `kl_ablation` (eq. rm_obj2, r_HF - beta * log(pi / pi_original), no task term), and the
   baseline `reward_engineering` (r_task - c * (0.01 ||tau||^2 + 0.02 tau . qdot), the torques
   from the actuators via `info["hand_torques"]`, the paper's coefficients).
4. Joint jerk (and actuator effort) of the original and the four fine-tuned policies: mean
   squared third difference of `info["joint_pos"]` (both hands, scaled to [-1, 1]) per step and
   joint, differences across an episode end left out, on rollouts from a seed no run trained on.

What is asserted, and why the margins are where they are (ranges over seeds 0-3 of everything:
RM, PPO, envs):

- The RM ranks held-out pairs by jerk (pair accuracy >= 0.9), and its term reaches the policy:
  r_HF and the shaped reward per step of the `rm` fine-tune are higher over its last 20
  iterations than over its first 20 (the shaped reward by more than 0.05).
- `rm` against `task`: sampled jerk below 0.98 of task's. More PPO on the task reward makes the
  policy jerkier (+8 to +14 % over the original); the RM term holds about half of that back
  (+4 to +9 %), so rm / task is 0.94-0.97. It does not take the policy below the original in
  100 iterations, and that is not asserted.
- `kl_ablation` against the original: without the task term pulling the other way, the RM alone
  takes the policy below where it started (0.983-0.996 of the original's jerk); its mean
  log-ratio to the original over the last 20 iterations is above 0 (it moved).
- `reward_engineering` against `task`: actuator effort below 0.95 of task's (0.81-0.94 on seeds
  0-2) at about the same task reward per step, with a penalty above 0 in its last metrics row.

Why these measures and settings:

- Jerk on sampled rollouts: the stochastic policy is what the RM reward was computed on while
  fine-tuning, and at this budget it is the measure that moves consistently. Deterministic
  (mean-action) rollouts of these tiny policies barely move (jerk ~1e-5, against ~2e-3 sampled)
  and rm and task swap order on one seed of four, so they are printed, not asserted. Both
  rollouts draw the same noise (one generator seed), so a ratio compares the policies, not two
  noise draws.
- 64 envs: with 16 (and 200 original iterations) rm / task spans 0.93-1.02 over seeds 0-2; the
  smaller batch is too noisy for this claim.
- beta 1, not the module default 20: at 20 a change of r_HF over its whole range buys a log-ratio
  of 0.005, and the policy stays where it started
  (docs/experiments/2026-12-14-loop-before-competent-originals/README.md, "Without the task
  reward"). beta 0.1 (0.979-1.005 of the original) and 200 iterations at beta 1 (0.983-0.993,
  seeds 1-3) are no better.
- init_noise_std 0.3: a policy trained for the paper's budget has an exploration std far below
  PPO's initial 0.8, which 50 CPU iterations do not reach, so the original starts there. At std
  0.8 the RM sees noise only (r_HF is nearly flat in the noise level there) and the fine-tune
  changes nothing.
- alpha 2 with c = 1 (`adaptive_c=False`): with the paper's alpha 0.2 and c = |mean r_task|
  (~0.04 per step here) the RM term is ~0.008 per step and needs the paper's 5000 iterations;
  this test checks the direction the RM reward moves the policy in 100.
- The gains are small because sampled jerk is mostly the exploration noise (state-independent
  std 0.3), and Adam at the adaptive lr (~1e-4 per step, the KL budget goes to the mean network)
  moves log-std by ~1e-2 in 2000 steps. The RM score rises much faster than jerk falls: part of
  what the policy learns is what the synthetic RM likes besides smoothness.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

import sim
from worker.training.finetune import FinetuneRewardConfig, PPORewardHook, actuator_effort, make_reward_wrapper
from worker.training.ppo import Agent, PPOConfig, train_policy
from worker.training.ppo.checkpoints import load_agent
from worker.training.rm.synthetic import jerk_labels
from worker.training.rm.trainer import RMTrainConfig, train_reward_model

pytestmark = [
    pytest.mark.skipif(not hasattr(sim, "make"), reason="sim has no tasks yet"),
    pytest.mark.slow,
]

TASK = "HandOver"
SEED = 0
# ---- budgets: tiny, since the claims are about the direction the policies move ----
RM_PAIRS, RM_STEPS, RM_BATCH = 400, 150, 1024
"""RM: 400 synthetic labelled pairs (two hands), 150 Adam steps of 1024 window pairs."""
NUM_ENVS = 64
ORIGINAL_ITERATIONS = 50
"""50 x 64 envs x 8 steps = 25600 env steps on the task reward."""
FINETUNE_ITERATIONS = 100
"""100 x 64 x 8 = 51200 env steps per fine-tune, the same for every variant."""
ALPHA = 2.0
BETA = 1.0
"""KL weight of the RM-only fine-tune (eq. rm_obj2)."""
EVAL_ENVS, EVAL_STEPS, EVAL_SEED = 8, 150, 1234
"""Jerk is measured on 8 envs x 150 control steps (2.5 s of sim time), a seed no run trained on."""


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _ppo_config(total_iterations: int) -> PPOConfig:
    return PPOConfig(
        task=TASK,
        num_envs=NUM_ENVS,
        seed=SEED,
        total_iterations=total_iterations,
        actor_hidden=(64, 64),
        critic_hidden=(64, 64),
        init_noise_std=0.3,
        checkpoint_every=total_iterations,
        eval_episodes=0,
    )


def rollout_measures(agent: Agent, deterministic: bool) -> tuple[float, float]:
    """Joint jerk and actuator effort of `EVAL_ENVS` x `EVAL_STEPS` rollouts.

    Jerk: mean squared third difference of `info["joint_pos"]` (both hands, scaled to [-1, 1]);
    differences that span an episode end are left out. Effort: the reward-engineering penalty
    without its scale, `c5 * ||tau||^2 + c6 * tau . qdot` over the hand joints, per step.
    """
    env = sim.make(TASK, num_envs=EVAL_ENVS, seed=EVAL_SEED)
    gen = torch.Generator().manual_seed(EVAL_SEED)
    cfg = FinetuneRewardConfig(variant="reward_engineering")
    try:
        obs = env.reset()
        joint_pos, done, effort = [], [], []
        for _ in range(EVAL_STEPS):
            obs, _reward, d, info = env.step(agent.act(obs, deterministic=deterministic, generator=gen))
            joint_pos.append(np.array(info["joint_pos"], dtype=np.float64))
            done.append(np.asarray(d, dtype=bool))
            effort.append(actuator_effort(info["hand_torques"], info["hand_qvel"], cfg.c5, cfg.c6))
    finally:
        env.close()
    jp, dn = np.stack(joint_pos), np.stack(done)  # [T, N, hands, 24], [T, N]
    jerk = np.diff(jp, n=3, axis=0)  # row t uses steps t .. t+3
    n = jerk.shape[0]
    crosses = dn[:n] | dn[1 : n + 1] | dn[2 : n + 2]  # an episode ended at t, t+1 or t+2
    per_row = (jerk**2).mean(axis=(2, 3))
    assert (~crosses).sum() > 0.9 * crosses.size
    return float(per_row[~crosses].mean()), float(np.mean(effort))


def test_rm_finetune_lowers_joint_jerk_on_handover(tmp_path: Path) -> None:
    torch.manual_seed(SEED)
    labels = jerk_labels(np.random.default_rng(SEED), RM_PAIRS, n_hands=2)
    rm_result = train_reward_model(
        labels, RMTrainConfig(max_steps=RM_STEPS, batch_size=RM_BATCH, early_stopping=False, seed=SEED)
    )
    assert rm_result.metrics["val_pair_accuracy"] >= 0.9  # the RM knows "smoother wins"
    rm = rm_result.model.eval()

    original = train_policy(_ppo_config(ORIGINAL_ITERATIONS), tmp_path / "original")
    start = original.checkpoints[-1]

    finetuned = {}
    for variant in ("rm", "task", "kl_ablation", "reward_engineering"):
        wrapper = make_reward_wrapper(
            FinetuneRewardConfig(variant=variant, alpha=ALPHA, adaptive_c=False, beta=BETA),
            rm,
            n_envs=NUM_ENVS,
            n_hands=2,
        )
        reference = load_agent(start).numpy_log_prob if variant == "kl_ablation" else None
        finetuned[variant] = train_policy(
            _ppo_config(FINETUNE_ITERATIONS),
            tmp_path / variant,
            reward_transform=PPORewardHook(wrapper, ref_log_prob_fn=reference),
            init_from=start,
        )

    policies = {"original": original.agent} | {variant: run.agent for variant, run in finetuned.items()}
    measured = {k: rollout_measures(a, deterministic=False) for k, a in policies.items()}
    sampled = {k: jerk for k, (jerk, _) in measured.items()}
    effort = {k: e for k, (_, e) in measured.items()}
    mean_action = {k: rollout_measures(a, deterministic=True)[0] for k, a in policies.items()}
    print("joint jerk, sampled:", {k: f"{v:.3g}" for k, v in sampled.items()})
    print("actuator effort, sampled:", {k: f"{v:.3g}" for k, v in effort.items()})
    print("joint jerk, deterministic:", {k: f"{v:.3g}" for k, v in mean_action.items()})

    # The RM term reached the policy: the mean shaped reward per step rose over the fine-tune.
    shaped = [m["shaped_reward"] for m in finetuned["rm"].metrics]
    # The metrics rows carry the RM term for the learning curves, and it rose with the shaped reward.
    r_hf = [m["r_hf"] for m in finetuned["rm"].metrics]
    assert all(np.isfinite(r_hf)) and np.mean(r_hf[-20:]) > np.mean(r_hf[:20])
    assert "r_hf" not in finetuned["task"].metrics[0]
    assert np.mean(shaped[-20:]) > np.mean(shaped[:20]) + 0.05  # seeds 0-3: +0.20 to +0.36
    # Same budget, same seed, same start: the RM fine-tune is clearly less jerky than task-only PPO.
    assert sampled["rm"] < 0.98 * sampled["task"]  # 0.94-0.97 on seeds 0-3
    # Without the task term pulling the other way, the RM alone takes the policy below where it started.
    assert np.mean([m["log_ratio"] for m in finetuned["kl_ablation"].metrics[-20:]]) > 0  # it moved
    assert sampled["kl_ablation"] < sampled["original"]  # 0.983-0.996 of it on seeds 0-3

    # The reward-engineering baseline penalises effort, with torques from the actuators, and gets less of it.
    assert finetuned["reward_engineering"].metrics[-1]["penalty"] > 0
    assert effort["reward_engineering"] < 0.95 * effort["task"]  # 0.81-0.94 on seeds 0-2
