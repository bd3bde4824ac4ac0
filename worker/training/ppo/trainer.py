"""PPO with the diversity loss, top to bottom: collect -> GAE -> clipped update -> metrics -> checkpoint.

`train_policy` trains one policy (resuming from its last checkpoint if there is one);
`train_policy_set` is Alg. 1: the policies of a task one after another, each against all finished ones.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worker.training.devices import torch_device
from worker.training.ppo.buffer import RolloutBuffer
from worker.training.ppo.checkpoints import (
    Checkpoint,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
    write_eval,
)
from worker.training.ppo.collect import EvalResult, evaluate_policy
from worker.training.ppo.config import PPOConfig
from worker.training.ppo.envs import (
    EnvFactory,
    ReportsStats,
    Resettable,
    RewardTransform,
    backend_env_factory,
    close_env,
    default_env_factory,
)
from worker.training.ppo.gae import compute_gae
from worker.training.ppo.losses import (
    adapt_learning_rate,
    annealed_learning_rate,
    clipped_policy_loss,
    diversity_loss,
    freeze,
    gaussian_kl,
    scheduled_log_std,
    value_loss,
)
from worker.training.ppo.metrics import EpisodeWindow, metrics_row
from worker.training.ppo.networks import Agent, agent_from_config

MetricsCallback = Callable[[dict[str, Any]], None]
"""Receives one plain dict row per iteration (see `train_policy` for the keys)."""
ProgressCallback = Callable[[int, int], None]
"""`(current, total)` iterations, after every iteration."""
CheckpointCallback = Callable[[Path, "EvalResult | None"], None]
"""`(checkpoint folder, evaluation or None)` after every checkpoint."""

EVAL_SEED_OFFSET = 104729
"""Checkpoint evaluations run their episodes on seed `config.seed + EVAL_SEED_OFFSET`: the same
episodes at every checkpoint of a run, other episodes than its training envs'."""

# Fields that change the networks or their inputs: a resumed run must agree on them.
_NETWORK_FIELDS = ("task", "actor_hidden", "critic_hidden", "normalize_obs", "obs_clip")
"""What a run that starts from another's weights (init_from) must share with it; its envs may differ."""
_ARCH_FIELDS = (*_NETWORK_FIELDS, "num_envs")


def start_mismatch(start: PPOConfig, cfg: PPOConfig) -> str | None:
    """Why a policy of config `cfg` cannot start from the weights of one trained with `start`
    (the first of :data:`_NETWORK_FIELDS` they differ on), or None when it can."""
    for name in _NETWORK_FIELDS:
        if getattr(start, name) != getattr(cfg, name):
            return f"its {name} is {getattr(start, name)!r}, this policy's is {getattr(cfg, name)!r}"
    return None


@dataclass
class TrainResult:
    agent: Agent
    run_dir: Path
    iteration: int
    """Last completed iteration."""
    start_iteration: int
    """First iteration this call ran (> 1 after a resume)."""
    checkpoints: list[Path] = field(default_factory=list)
    evaluations: list[EvalResult] = field(default_factory=list)
    metrics: list[dict[str, Any]] = field(default_factory=list)


def train_policy(
    config: PPOConfig,
    run_dir: str | Path,
    *,
    finished: Sequence[Agent] = (),
    env_factory: EnvFactory = default_env_factory,
    reward_transform: RewardTransform | None = None,
    init_from: str | Path | None = None,
    on_metrics: MetricsCallback | None = None,
    on_progress: ProgressCallback | None = None,
    on_checkpoint: CheckpointCallback | None = None,
) -> TrainResult:
    """Train one policy for `config.total_iterations`, checkpointing into `run_dir/checkpoints`.

    If `run_dir` holds a checkpoint, training continues after its iteration with the saved weights,
    normaliser, optimiser state, lr and RNG states (the envs restart from a reset). `finished` are
    the frozen policies S of Alg. 1, used by the `diversity` variant. `init_from` (a checkpoint
    folder of the same task and networks) initialises the weights and normaliser of a fresh run:
    a fine-tune, or an original that starts from a pretrained policy.

    Metrics rows: iteration, total_iterations, global_step, variant, n_finished, task_reward and
    shaped_reward (mean per env step of the rollout), episode_return, episode_shaped_return,
    episode_length, success_rate (over the last EPISODE_WINDOW finished episodes, None before the
    first), episodes_finished (this iteration), kl, kl_max, lr, lr_mean, pg_loss, v_loss, entropy,
    diversity_loss, clip_fraction, action_std, collect_s, update_s, iteration_s, env_steps_per_s,
    then the reward transform's stats averaged over the rollout (`metrics.py: metrics_row`).

    `kl` and `kl_max` are the mean and max over the iteration's minibatches of KL(collection
    policy || policy before that minibatch's step), joint over action dims: it grows through the
    epochs, and the first minibatch reads 0. `lr` is the lr after the iteration's last adaptation
    (what the next iteration starts with); `lr_mean` the mean lr its minibatch steps used. With the
    adaptive schedule these differ a lot: lr rises by 1.5 per minibatch while KL is small and falls
    once it is large, so a high `kl` next to an `lr` at its floor is the schedule at work.
    """
    cfg = config
    dev = torch_device(cfg.device)
    if env_factory is default_env_factory:
        env_factory = backend_env_factory(cfg.sim_backend, cfg.sim_device)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    mb_gen = torch.Generator().manual_seed(cfg.seed)

    # ---- resume or start ----
    resume = latest_checkpoint(run_dir)
    start_iteration, global_step, lr = 1, 0, cfg.learning_rate
    saved = load_checkpoint(resume) if resume is not None else None
    if saved is not None:
        for name in _ARCH_FIELDS:
            if getattr(saved.config, name) != getattr(cfg, name):
                raise ValueError(f"cannot resume {resume}: {name} differs from the saved config")
        start_iteration = saved.iteration + 1
        global_step = int(saved.state["global_step"])
        lr = float(saved.state["lr"])

    if saved is None and init_from is None and cfg.noise_std_from_start:
        raise ValueError(
            "noise_std_from_start needs a start checkpoint (init_from); this run starts from scratch"
        )

    # A resumed run reseeds its envs so it does not replay the first run's episodes.
    env_seed = cfg.seed if saved is None else cfg.seed + 7919 * start_iteration
    env = env_factory(cfg.task, cfg.num_envs, env_seed)
    N, T = env.num_envs, cfg.rollout_steps
    assert cfg.num_envs == N, "env.num_envs must equal config.num_envs"

    agent = agent_from_config(cfg, env.obs_dim, env.act_dim)
    start: Checkpoint | None = None
    # (init, final) action std of the schedule; final None: the std is learned.
    noise_std: tuple[float, float | None] = (cfg.init_noise_std, cfg.final_noise_std)
    if saved is not None:
        agent.load_state_dict(saved.agent.state_dict())
        if "noise_std" in saved.state:  # held at its start's (noise_std_from_start)
            noise_std = (float(saved.state["noise_std"][0]), float(saved.state["noise_std"][1]))
    elif init_from is not None:
        start = load_checkpoint(init_from, with_optimizer=cfg.init_optimizer)
        mismatch = start_mismatch(start.config, cfg)
        if mismatch is not None:
            raise ValueError(f"cannot start from {init_from}: {mismatch}")
        agent.load_state_dict(start.agent.state_dict())
        if cfg.noise_std_from_start:
            held = float(start.agent.log_std.detach().exp().mean())
            noise_std = (held, held)
    agent.to(dev)
    optimizer = torch.optim.Adam(agent.parameters(), lr=lr, fused=True)  # fused: ~3x faster step on CPU
    if start is not None and cfg.init_optimizer:
        if "optimizer" not in start.optim:
            raise ValueError(f"cannot take the optimiser of {init_from}: it saved none (init_optimizer)")
        optimizer.load_state_dict(start.optim["optimizer"])
    if saved is not None and "optimizer" in saved.optim:
        optimizer.load_state_dict(saved.optim["optimizer"])
        torch.set_rng_state(saved.optim["torch_rng"])
        mb_gen.set_state(saved.optim["minibatch_rng"])
    for group in optimizer.param_groups:
        group["lr"] = lr

    xi, ent_coef = cfg.effective_xi, cfg.effective_entropy_coef
    frozen = [freeze(copy.deepcopy(p).to(dev)) for p in finished] if xi > 0 else []
    value_clip = cfg.clip_range if cfg.clip_value_loss else None

    buf = RolloutBuffer(T, N, env.obs_dim, env.act_dim, device=dev)
    result = TrainResult(
        agent=agent, run_dir=run_dir, iteration=start_iteration - 1, start_iteration=start_iteration
    )
    obs = torch.as_tensor(env.reset(), dtype=torch.float32, device=dev)
    ep_return, ep_shaped, ep_len = np.zeros(N), np.zeros(N), np.zeros(N, dtype=np.int64)
    episodes = EpisodeWindow()

    for iteration in range(start_iteration, cfg.total_iterations + 1):
        t0 = time.perf_counter()
        if cfg.anneal_lr:
            lr = annealed_learning_rate(cfg.learning_rate, iteration, cfg.total_iterations)
            for group in optimizer.param_groups:
                group["lr"] = lr
        if noise_std[1] is not None:
            with torch.no_grad():
                agent.log_std.fill_(
                    scheduled_log_std(noise_std[0], noise_std[1], iteration, cfg.total_iterations)
                )
        episodes_finished = 0
        reward_terms: dict[str, list[float]] = {}

        # ---- 1. collect T steps from N envs ----
        for t in range(T):
            with torch.no_grad():
                dist = agent.distribution(obs)
                action = dist.sample()
                value = agent.value(obs)
            obs_np, action_np = obs.cpu().numpy(), action.cpu().numpy()
            next_obs, task_reward, done, info = env.step(np.clip(action_np, -1.0, 1.0))
            task_reward = np.asarray(task_reward, dtype=np.float32)
            done = np.asarray(done, dtype=bool)
            if reward_transform is None:
                reward = task_reward
            else:
                reward = np.asarray(
                    reward_transform(task_reward, info, obs_np, action_np, agent.numpy_log_prob),
                    dtype=np.float32,
                )
                assert reward.shape == (N,), "reward_transform must return [N]"
                if isinstance(reward_transform, Resettable):
                    reward_transform.reset(done)
                if isinstance(reward_transform, ReportsStats):
                    for key, value in reward_transform.stats().items():
                        reward_terms.setdefault(key, []).append(value)
            if cfg.success_bonus:
                reward = reward + cfg.success_bonus * np.asarray(info["step_success"], dtype=np.float32)

            buf.obs[t] = obs
            buf.actions[t] = action
            buf.log_probs[t] = dist.log_prob(action).sum(-1)
            buf.values[t] = value
            buf.mu[t] = dist.mean
            buf.sigma[t] = dist.stddev
            buf.rewards[t] = torch.as_tensor(reward, device=dev)
            buf.task_rewards[t] = torch.as_tensor(task_reward, device=dev)
            buf.dones[t] = torch.as_tensor(done, dtype=torch.float32, device=dev)
            buf.bootstrap[t] = 0.0
            if cfg.bootstrap_truncated and "final_obs" in info:
                cut = torch.as_tensor(np.asarray(info["truncated"], dtype=bool) & done, device=dev)
                if cut.any():
                    with torch.no_grad():
                        final_obs = torch.as_tensor(
                            np.asarray(info["final_obs"]), dtype=torch.float32, device=dev
                        )
                        buf.bootstrap[t, cut] = cfg.gamma * agent.value(final_obs[cut])

            ep_return += task_reward
            ep_shaped += reward
            ep_len += 1
            success = np.asarray(info["success"], dtype=bool)
            for i in np.flatnonzero(done):
                episodes.add(float(ep_return[i]), float(ep_shaped[i]), int(ep_len[i]), float(success[i]))
            episodes_finished += int(done.sum())
            ep_return[done], ep_shaped[done], ep_len[done] = 0.0, 0.0, 0
            obs = torch.as_tensor(next_obs, dtype=torch.float32, device=dev)
        global_step += N * T
        t_collect = time.perf_counter()

        # ---- 2. advantages ----
        with torch.no_grad():
            last_value = agent.value(obs)
        buf.advantages, buf.returns = compute_gae(
            buf.rewards + buf.bootstrap, buf.values, buf.dones, last_value, cfg.gamma, cfg.gae_lambda
        )
        if cfg.normalize_advantages:
            buf.advantages = (buf.advantages - buf.advantages.mean()) / (buf.advantages.std() + 1e-8)

        # ---- 3. update: epochs x minibatches ----
        stats: dict[str, list[float]] = {k: [] for k in ("kl", "lr", "pg", "v", "ent", "div", "clipfrac")}
        for _epoch in range(cfg.num_epochs):
            for mb in buf.minibatches(cfg.num_minibatches, mb_gen):
                dist = agent.distribution(mb.obs)
                new_log_prob = dist.log_prob(mb.actions).sum(-1)

                with torch.no_grad():
                    kl = gaussian_kl(mb.mu, mb.sigma, dist.mean, dist.stddev).item()
                if cfg.adaptive_lr:
                    lr = adapt_learning_rate(lr, kl, cfg.desired_kl, cfg.lr_min, cfg.lr_max)
                    for group in optimizer.param_groups:
                        group["lr"] = lr

                pg_loss = clipped_policy_loss(new_log_prob, mb.log_probs, mb.advantages, cfg.clip_range)
                v_loss = value_loss(agent.value(mb.obs), mb.values, mb.returns, value_clip)
                entropy = dist.entropy().sum(-1).mean()
                sampled = dist.rsample() if frozen else mb.actions  # reparameterised: grad reaches theta
                div_loss = diversity_loss(mb.obs, sampled, frozen, cfg.diversity_delta)
                loss = pg_loss + cfg.value_loss_coef * v_loss - ent_coef * entropy + xi * div_loss

                optimizer.zero_grad()
                loss.backward()
                if noise_std[1] is not None:
                    agent.log_std.grad = None  # the schedule sets it; Adam skips a parameter without grad
                torch.nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
                optimizer.step()

                with torch.no_grad():
                    ratio = torch.exp(new_log_prob - mb.log_probs)
                    stats["clipfrac"].append(((ratio - 1.0).abs() > cfg.clip_range).float().mean().item())
                stats["kl"].append(kl)
                stats["lr"].append(lr)
                stats["pg"].append(pg_loss.item())
                stats["v"].append(v_loss.item())
                stats["ent"].append(entropy.item())
                stats["div"].append(div_loss.item())

        # The normaliser moves once per iteration, after the update (collection and update agree).
        agent.obs_norm.update(buf.obs)
        t_update = time.perf_counter()

        # ---- 4. metrics ----
        row = metrics_row(
            cfg,
            iteration=iteration,
            global_step=global_step,
            n_finished=len(frozen),
            buf=buf,
            episodes=episodes,
            episodes_finished=episodes_finished,
            stats=stats,
            lr=lr,
            action_std=agent.log_std.exp().mean().item(),
            reward_terms=reward_terms,
            t0=t0,
            t_collect=t_collect,
            t_update=t_update,
        )
        result.metrics.append(row)
        result.iteration = iteration
        if on_metrics is not None:
            on_metrics(row)

        # ---- 5. checkpoint (+ evaluation) ----
        if iteration % cfg.checkpoint_every == 0 or iteration == cfg.total_iterations:
            optim_state = {
                "optimizer": optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "minibatch_rng": mb_gen.get_state(),
            }
            state: dict[str, Any] = {
                "global_step": global_step, "lr": lr, "variant": cfg.variant, "n_finished": len(frozen)
            }  # fmt: skip
            if cfg.noise_std_from_start:
                state["noise_std"] = list(noise_std)  # a resumed run holds the same std
            path = save_checkpoint(run_dir, iteration, agent, cfg, state, optim_state)
            result.checkpoints.append(path)
            evaluation = None
            if cfg.eval_episodes > 0:
                evaluation = evaluate_policy(
                    agent,
                    cfg.task,
                    cfg.eval_episodes,
                    cfg.keep_success_threshold,
                    seed=cfg.seed + EVAL_SEED_OFFSET,
                    deterministic=cfg.eval_deterministic,
                    env_factory=env_factory,
                )
                write_eval(path, {"iteration": iteration, **evaluation.to_dict()})
                result.evaluations.append(evaluation)
            if on_checkpoint is not None:
                on_checkpoint(path, evaluation)
        if on_progress is not None:
            on_progress(iteration, cfg.total_iterations)

    close_env(env)
    if saved is not None and result.iteration == saved.iteration:
        result.checkpoints.append(saved.path)  # already complete: nothing ran
    return result


def train_policy_set(
    config: PPOConfig,
    root_dir: str | Path,
    num_policies: int,
    *,
    env_factory: EnvFactory = default_env_factory,
    on_metrics: MetricsCallback | None = None,
    on_progress: ProgressCallback | None = None,
    on_checkpoint: CheckpointCallback | None = None,
) -> list[TrainResult]:
    """Alg. 1: S = {}; for i in 1..n: train pi_i with -J(pi_i) + xi * l_d(S); S = S + {pi_i}.

    Policy i uses seed `config.seed + i` and lives in `root_dir/policy_{i}`; a finished policy is
    not retrained (its last checkpoint is already at `total_iterations`), so the set resumes too.
    Only the `diversity` variant uses S; `none` and `entropy` train the same loop without it.
    Metrics rows get `policy_index`; progress counts iterations over the whole set.
    """
    root = Path(root_dir)
    finished: list[Agent] = []
    results: list[TrainResult] = []
    total = num_policies * config.total_iterations
    for i in range(num_policies):
        cfg_i = replace(config, seed=config.seed + i)

        def rows(row: dict[str, Any], i: int = i) -> None:
            if on_metrics is not None:
                on_metrics({"policy_index": i, **row})

        def progress(current: int, _total: int, i: int = i) -> None:
            if on_progress is not None:
                on_progress(i * config.total_iterations + current, total)

        res = train_policy(
            cfg_i,
            root / f"policy_{i}",
            finished=finished,
            env_factory=env_factory,
            on_metrics=rows,
            on_progress=progress,
            on_checkpoint=on_checkpoint,
        )
        results.append(res)
        finished.append(freeze(copy.deepcopy(res.agent)))
    return results
