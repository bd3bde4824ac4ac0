from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from worker.training.ppo import (
    PPOConfig,
    config_for_task,
    kept_checkpoints,
    load_agent,
    train_policy,
    train_policy_set,
)
from worker.training.ppo.gae import compute_gae


def tiny(**kw: Any) -> PPOConfig:
    base: dict[str, Any] = {
        "task": "toy",
        "num_envs": 16,
        "rollout_steps": 16,
        "actor_hidden": (32, 32),
        "critic_hidden": (32, 32),
        "total_iterations": 30,
        "checkpoint_every": 10,
        "eval_episodes": 0,
        "seed": 0,
    }
    return PPOConfig(**{**base, **kw})


def test_config_defaults_overrides_and_json(tmp_path: Path) -> None:
    cfg = PPOConfig()
    assert (cfg.rollout_steps, cfg.num_epochs, cfg.num_minibatches, cfg.clip_range) == (8, 5, 4, 0.2)
    assert (cfg.gamma, cfg.gae_lambda, cfg.learning_rate, cfg.desired_kl) == (0.96, 0.95, 3e-4, 0.016)
    assert (cfg.value_loss_coef, cfg.max_grad_norm, cfg.init_noise_std, cfg.obs_clip) == (2.0, 1.0, 0.8, 5.0)
    assert cfg.actor_hidden == cfg.critic_hidden == (1024, 1024, 512)
    lift = config_for_task("LiftUnderarm")
    assert (lift.rollout_steps, lift.num_epochs) == (20, 10)
    stack = config_for_task("BlockStack", seed=3)
    assert (stack.num_minibatches, stack.num_epochs, stack.gamma, stack.seed) == (8, 2, 0.9, 3)
    assert config_for_task("TwoCatchUnderarm").effective_entropy_coef == 0.02
    assert PPOConfig(variant="entropy").effective_entropy_coef == 0.02
    assert PPOConfig(variant="none", xi=0.3).effective_xi == 0.0
    assert PPOConfig(variant="diversity", xi=0.3).effective_xi == 0.3
    cfg.save_json(tmp_path / "c.json")
    assert PPOConfig.load_json(tmp_path / "c.json") == cfg
    with pytest.raises(ValueError):
        PPOConfig(variant="bogus")  # type: ignore[arg-type]


def test_tiny_budget_raises_toy_task_reward(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    res = train_policy(tiny(), tmp_path, env_factory=toy_factory)
    r = [m["task_reward"] for m in res.metrics]
    first, last = float(np.mean(r[:3])), float(np.mean(r[-3:]))
    assert first < -1.0
    assert last > first + 0.3
    assert res.metrics[-1]["success_rate"] > res.metrics[2]["success_rate"]


def test_training_is_deterministic_under_a_seed(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    cfg = tiny(total_iterations=3)
    a = train_policy(cfg, tmp_path / "a", env_factory=toy_factory)
    b = train_policy(cfg, tmp_path / "b", env_factory=toy_factory)
    keys = ("task_reward", "kl", "lr", "pg_loss", "v_loss")
    assert [[m[k] for k in keys] for m in a.metrics] == [[m[k] for k in keys] for m in b.metrics]


def test_metrics_progress_checkpoints_and_reward_hook(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    class Hook:
        def __init__(self) -> None:
            self.resets: list[np.ndarray] = []
            self.log_prob_shapes: list[tuple[int, ...]] = []

        def __call__(self, task_reward, info, obs, actions, log_prob_fn):  # type: ignore[no-untyped-def]
            assert obs.shape == (16, 9) and actions.shape == (16, 4)
            assert info["joint_pos"].shape == (16, 2, 24)
            lp = log_prob_fn(obs, actions)
            self.log_prob_shapes.append(lp.shape)
            assert np.all(lp < 0.0) and lp.dtype == np.float32  # joint density of 4 dims, std ~0.8
            return task_reward + 1.0

        def reset(self, done: np.ndarray) -> None:
            self.resets.append(done.copy())

    hook = Hook()
    rows: list[dict[str, Any]] = []
    progress: list[tuple[int, int]] = []
    ckpts: list[tuple[Path, Any]] = []
    cfg = tiny(total_iterations=4, checkpoint_every=2, eval_episodes=4, keep_success_threshold=0.0)
    res = train_policy(
        cfg,
        tmp_path,
        env_factory=toy_factory,
        reward_transform=hook,
        on_metrics=rows.append,
        on_progress=lambda c, t: progress.append((c, t)),
        on_checkpoint=lambda p, e: ckpts.append((p, e)),
    )
    assert progress == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    for r in rows:
        assert r["shaped_reward"] == pytest.approx(r["task_reward"] + 1.0, abs=1e-5)
        assert {"kl", "lr", "pg_loss", "v_loss", "success_rate", "episode_length", "entropy"} <= set(r)
        assert all(isinstance(v, (int, float, str, type(None))) for v in r.values())
    json.dumps(rows)  # plain rows, ready for a DB writer
    assert rows[-1]["episode_length"] == 20.0
    assert len(hook.resets) == 4 * 16 and hook.log_prob_shapes[0] == (16,)
    assert sum(int(d.sum()) for d in hook.resets) == (4 * 16 // 20) * 16  # 3 time-outs per env

    assert [p.name for p, _ in ckpts] == ["iter_000002", "iter_000004"]
    path = ckpts[-1][0]
    for name in ("model.safetensors", "optimizer.pt", "config.json", "state.json", "eval.json"):
        assert (path / name).is_file()
    weights = load_file(str(path / "model.safetensors"))
    assert {"log_std", "obs_norm.mean", "obs_norm.var"} <= set(weights)
    ev = json.loads((path / "eval.json").read_text())
    assert ev["episodes"] == 4 and ev["kept"] is True and 0.0 <= ev["success_rate"] <= 1.0
    assert json.loads((path / "state.json").read_text())["iteration"] == 4
    assert kept_checkpoints(tmp_path) == [p for p, _ in ckpts]  # threshold 0: all kept
    agent = load_agent(path)
    obs = np.random.default_rng(0).normal(size=(5, 9)).astype(np.float32)
    assert np.array_equal(agent.act(obs, deterministic=True), res.agent.act(obs, deterministic=True))


def test_running_normalisation_is_saved_with_the_weights(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    res = train_policy(tiny(total_iterations=2, normalize_obs=True), tmp_path, env_factory=toy_factory)
    assert res.agent.obs_norm.count.item() == pytest.approx(2 * 16 * 16, abs=1e-3)
    loaded = load_agent(res.checkpoints[-1])
    assert torch.equal(loaded.obs_norm.mean, res.agent.obs_norm.mean)
    assert loaded.obs_norm.enabled


def test_alg1_trains_policy_2_against_policy_1(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    rows: list[dict[str, Any]] = []
    progress: list[tuple[int, int]] = []
    cfg = tiny(total_iterations=3, variant="diversity", xi=0.5, checkpoint_every=3)
    results = train_policy_set(
        cfg,
        tmp_path,
        2,
        env_factory=toy_factory,
        on_metrics=rows.append,
        on_progress=lambda c, t: progress.append((c, t)),
    )
    first = [r for r in rows if r["policy_index"] == 0]
    second = [r for r in rows if r["policy_index"] == 1]
    assert [r["n_finished"] for r in first] == [0, 0, 0]
    assert all(r["diversity_loss"] == 0.0 for r in first)
    assert [r["n_finished"] for r in second] == [1, 1, 1]
    assert all(r["diversity_loss"] > 0.0 for r in second)
    assert progress[-1] == (6, 6) and len(progress) == 6
    # policy 1 is frozen while policy 2 trains: its weights equal its last checkpoint
    saved = load_agent(results[0].checkpoints[-1]).state_dict()
    assert all(torch.equal(v, results[0].agent.state_dict()[k]) for k, v in saved.items())
    assert results[1].run_dir.name == "policy_1"

    # running the set again is a no-op: both policies are complete
    again = train_policy_set(cfg, tmp_path, 2, env_factory=toy_factory)
    assert [r.metrics for r in again] == [[], []]


def test_variant_none_ignores_the_finished_set(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    rows: list[dict[str, Any]] = []
    train_policy_set(tiny(total_iterations=1), tmp_path, 2, env_factory=toy_factory, on_metrics=rows.append)
    assert [r["n_finished"] for r in rows] == [0, 0]
    assert [r["diversity_loss"] for r in rows] == [0.0, 0.0]


def test_bootstrap_truncated_adds_discounted_final_value_on_time_outs(
    tmp_path: Path,
    toy_factory,
    monkeypatch: pytest.MonkeyPatch,  # type: ignore[no-untyped-def]
) -> None:
    from worker.training.ppo import trainer

    seen: list[torch.Tensor] = []

    def spy(rewards, values, dones, last_value, gamma, lam):  # type: ignore[no-untyped-def]
        seen.append(rewards.clone())
        return compute_gae(rewards, values, dones, last_value, gamma, lam)

    monkeypatch.setattr(trainer, "compute_gae", spy)
    for flag in (False, True):
        cfg = tiny(total_iterations=1, rollout_steps=20, bootstrap_truncated=flag)
        train_policy(cfg, tmp_path / str(flag), env_factory=toy_factory)
    plain, boot = seen
    assert torch.equal(plain[:19], boot[:19])  # only the time-out step (t = 19, all envs) changes
    assert not torch.allclose(plain[19], boot[19])


def test_init_from_a_checkpoint_starts_a_new_run_from_its_weights(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    first = train_policy(
        tiny(total_iterations=2, normalize_obs=True), tmp_path / "a", env_factory=toy_factory
    )
    rows: list[dict[str, Any]] = []
    second = train_policy(
        tiny(total_iterations=0, normalize_obs=True),
        tmp_path / "b",
        env_factory=toy_factory,
        init_from=first.checkpoints[-1],
        on_metrics=rows.append,
    )
    assert rows == [] and second.iteration == 0
    a, b = first.agent.state_dict(), second.agent.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_init_optimizer_continues_the_starting_checkpoints_adam_moments(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    from worker.training.ppo.checkpoints import load_checkpoint

    first = train_policy(tiny(total_iterations=2), tmp_path / "a", env_factory=toy_factory)
    start = load_checkpoint(first.checkpoints[-1]).optim["optimizer"]["state"]

    def steps_and_moment(run: str, **overrides: Any) -> tuple[float, torch.Tensor]:
        result = train_policy(
            tiny(total_iterations=1, **overrides), tmp_path / run, env_factory=toy_factory,
            init_from=first.checkpoints[-1],
        )  # fmt: skip
        state = load_checkpoint(result.checkpoints[-1]).optim["optimizer"]["state"][0]
        return float(state["step"]), state["exp_avg_sq"]

    cfg = tiny()
    per_iteration = cfg.num_epochs * cfg.num_minibatches
    fresh_steps, fresh_moment = steps_and_moment("fresh")
    taken_steps, taken_moment = steps_and_moment("taken", init_optimizer=True)
    assert fresh_steps == per_iteration
    assert taken_steps == float(start[0]["step"]) + per_iteration
    assert not torch.allclose(fresh_moment, taken_moment)


def test_noise_std_from_start_holds_the_start_checkpoints_std_through_a_resume(
    tmp_path: Path, toy_factory
) -> None:  # type: ignore[no-untyped-def]
    from worker.training.ppo.losses import scheduled_log_std

    # A start taken in the middle of its schedule (std 0.8 -> 0.1 over 8 iterations, saved at 4).
    schedule = {"init_noise_std": 0.8, "final_noise_std": 0.1}
    first = train_policy(
        tiny(total_iterations=8, checkpoint_every=4, **schedule), tmp_path / "a", env_factory=toy_factory
    )
    start = first.checkpoints[0]
    mid_std = float(np.exp(scheduled_log_std(0.8, 0.1, 4, 8)))
    assert [round(m["action_std"], 6) for m in first.metrics][3] == round(mid_std, 6)

    def fine_tune(run: str, total: int, **overrides: Any) -> list[float]:
        rows: list[dict[str, Any]] = []
        train_policy(
            tiny(total_iterations=total, checkpoint_every=2, init_noise_std=0.1, final_noise_std=0.1, **overrides),
            tmp_path / run, env_factory=toy_factory, init_from=start, on_metrics=rows.append,
        )  # fmt: skip
        return [m["action_std"] for m in rows]

    assert fine_tune("fixed", 4) == pytest.approx([0.1] * 4)  # the config's std: a 0.46 -> 0.1 jump
    assert fine_tune("held", 4, noise_std_from_start=True) == pytest.approx([mid_std] * 4)
    # Resumed (here: extended to 6 iterations), it holds the same std, not the config's 0.1.
    assert fine_tune("held", 6, noise_std_from_start=True) == pytest.approx([mid_std] * 2)
    with pytest.raises(ValueError, match="noise_std_from_start needs a start checkpoint"):
        train_policy(tiny(noise_std_from_start=True), tmp_path / "scratch", env_factory=toy_factory)


def test_adaptive_lr_stays_in_bounds_and_kl_is_reported(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    res = train_policy(tiny(total_iterations=8), tmp_path, env_factory=toy_factory)
    lrs = [m["lr"] for m in res.metrics]
    assert all(1e-5 <= lr <= 1e-2 for lr in lrs)
    assert len(set(lrs)) > 1  # the schedule moved
    assert all(m["kl"] >= 0.0 for m in res.metrics)
    fixed = train_policy(
        tiny(total_iterations=2, adaptive_lr=False), tmp_path / "fixed", env_factory=toy_factory
    )
    assert [m["lr"] for m in fixed.metrics] == [3e-4, 3e-4]


def test_presets_layer_under_task_overrides_and_env_steps_set_the_iterations() -> None:
    from worker.training.ppo.config import PRESETS, iterations_for_env_steps

    assert config_for_task("HandOver", "paper") == config_for_task("HandOver") == PPOConfig(task="HandOver")
    cpu = config_for_task("HandOver", "cpu")
    for name, value in PRESETS["cpu"].items():
        assert getattr(cpu, name) == value, name
    # The paper's per-task column still wins over the preset, and explicit overrides win over both.
    lift = config_for_task("LiftUnderarm", "cpu", num_epochs=3)
    assert (lift.rollout_steps, lift.num_epochs, lift.actor_hidden) == (20, 3, PRESETS["cpu"]["actor_hidden"])
    # 64 envs x 8 steps = 512 per iteration: 1000 steps need 2 iterations, 1024 exactly 2, 1025 three.
    assert iterations_for_env_steps(1000, 64, 8) == 2
    assert [config_for_task("HandOver", "cpu", env_steps=n).total_iterations for n in (1024, 1025)] == [2, 3]
    assert config_for_task("HandOver", "cpu", env_steps=2048, num_envs=256).total_iterations == 1
    with pytest.raises(ValueError, match="preset must be one of"):
        config_for_task("HandOver", "gpu")
    with pytest.raises(ValueError, match="not both"):
        config_for_task("HandOver", env_steps=1000, total_iterations=3)
    with pytest.raises(ValueError, match="env_steps must be >= 1"):
        config_for_task("HandOver", env_steps=0)


def test_anneal_lr_falls_linearly_over_the_budget_and_follows_an_extended_one(
    tmp_path: Path, toy_factory
) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    cfg = tiny(adaptive_lr=False, anneal_lr=True, learning_rate=1e-3, total_iterations=10, checkpoint_every=5)
    first = train_policy(cfg, tmp_path, env_factory=toy_factory)
    assert [m["lr"] for m in first.metrics] == pytest.approx([1e-3 * (1 - k / 10) for k in range(10)])
    # Resumed with a budget of 20, iterations 11-20 follow the new schedule.
    more = train_policy(dataclasses.replace(cfg, total_iterations=20), tmp_path, env_factory=toy_factory)
    assert [m["lr"] for m in more.metrics] == pytest.approx([1e-3 * (1 - k / 20) for k in range(10, 20)])
    with pytest.raises(ValueError, match="anneal_lr needs adaptive_lr=False"):
        PPOConfig(anneal_lr=True)


def test_a_noise_std_schedule_sets_the_std_each_iteration_and_survives_resume(
    tmp_path: Path, toy_factory
) -> None:  # type: ignore[no-untyped-def]
    import dataclasses
    import math

    cfg = tiny(init_noise_std=0.8, final_noise_std=0.1, total_iterations=8, checkpoint_every=4)
    first = train_policy(cfg, tmp_path, env_factory=toy_factory)
    # log-linear from 0.8 at iteration 1 to 0.1 at iteration 8, the same in every action dimension
    expected = [0.8 * (0.1 / 0.8) ** (k / 7) for k in range(8)]
    assert [m["action_std"] for m in first.metrics] == pytest.approx(expected, rel=1e-5)
    assert torch.allclose(first.agent.log_std, torch.full_like(first.agent.log_std, math.log(0.1)))
    # A learned std moves under the same updates; the scheduled one only follows the schedule.
    learned = train_policy(
        tiny(total_iterations=8, checkpoint_every=4), tmp_path / "learned", env_factory=toy_factory
    )
    assert learned.metrics[-1]["action_std"] != pytest.approx(0.8, abs=1e-6)
    # Resumed with a longer budget, the schedule is recomputed over the new total.
    more = train_policy(dataclasses.replace(cfg, total_iterations=16), tmp_path, env_factory=toy_factory)
    assert [m["action_std"] for m in more.metrics] == pytest.approx(
        [0.8 * (0.1 / 0.8) ** (k / 15) for k in range(8, 16)], rel=1e-5
    )
    with pytest.raises(ValueError, match="final_noise_std must be > 0"):
        PPOConfig(final_noise_std=0.0)


def test_success_bonus_pays_each_step_inside_the_success_test_and_stays_out_of_task_rewards(
    tmp_path: Path, toy_factory
) -> None:  # type: ignore[no-untyped-def]
    step_successes: list[float] = []

    def spying_factory(task: str, num_envs: int, seed: int):  # type: ignore[no-untyped-def]
        env = toy_factory(task, num_envs, seed)
        step = env.step

        def recorded_step(actions: np.ndarray):  # type: ignore[no-untyped-def]
            out = step(actions)
            step_successes.append(float(np.mean(out[3]["step_success"])))
            return out

        env.step = recorded_step
        return env

    cfg = tiny(total_iterations=12, success_bonus=2.5)
    res = train_policy(cfg, tmp_path, env_factory=spying_factory)
    per_iteration = np.asarray(step_successes).reshape(12, cfg.rollout_steps).mean(axis=1)
    assert per_iteration.max() > 0.0  # the toy task is solved now and then within 12 iterations
    for row, success in zip(res.metrics, per_iteration, strict=True):
        assert row["shaped_reward"] == pytest.approx(row["task_reward"] + 2.5 * success, abs=1e-5)
    plain = train_policy(tiny(total_iterations=1), tmp_path / "plain", env_factory=toy_factory)
    assert plain.metrics[0]["shaped_reward"] == plain.metrics[0]["task_reward"]
    with pytest.raises(ValueError, match="success_bonus"):
        tiny(success_bonus=-1.0)
