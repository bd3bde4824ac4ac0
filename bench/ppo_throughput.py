"""PPO env steps/s (collect + update) vs batched sim stepping alone with random actions.

Same task, same N, same process. The baseline is the loop a user would write: `sim.make(task, N)`,
`reset()`, then `step(uniform random actions in [-1, 1])` and nothing else. PPO is
`worker.training.ppo.train_policy` with each preset's config for the task (`paper`: networks
[1024, 1024, 512]; `cpu`: the preset of docs/ppo.md); its rate is N * rollout_steps / iteration_s,
where iteration_s covers collection (policy inference + env stepping + storage), GAE and the update.
Checkpoint writing and env construction are excluded. Rounds alternate baseline and PPO (PPO resumes
its run each round) so load from other processes hits both alike; medians are reported.

It also times the networks alone: the forward passes of collection and the forward + backward +
Adam steps of the update, with the same nets, batch and minibatch sizes on random tensors and no
PPO bookkeeping. No PPO implementation on this CPU can beat `N * rollout_steps / (sim time of
one iteration + that network time)`; its ratio to the baseline (`bound_ratio`) says whether the
goal is reachable at all with these nets.

Goal: PPO / networks-alone bound >= 0.9 with the paper's networks (the headline: `value` is the
paper preset's PPO rate, `baseline` its bound), and the `cpu` preset's env steps/s, also against
its bound and against the sim alone. The last line printed is one JSON object
`{"metric", "value", "baseline", "ratio", "unit", ...}`.

    .venv/bin/python bench/ppo_throughput.py [--task HandOver] [--num-envs 64] [--rounds 3]
        [--iterations 3] [--threads N] [--hidden H ...] [--device cuda] [--backend warp --sim-device cuda]

``--device`` puts the networks (PPO's and the networks-alone timing) on a torch device;
``--backend warp`` steps the envs (PPO's and the baseline's) with MuJoCo Warp on ``--sim-device``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def sim_steps_per_s(
    task: str, num_envs: int, steps: int, seed: int, backend: str = "mujoco", sim_device: str = "cpu"
) -> float:
    import sim

    env = sim.make(task, num_envs=num_envs, seed=seed, backend=backend, device=sim_device)
    rng = np.random.default_rng(seed)
    env.reset()
    actions = rng.uniform(-1.0, 1.0, size=(steps + 1, num_envs, env.act_dim)).astype(np.float32)
    env.step(actions[0])  # warm-up
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        env.step(actions[k])
    return num_envs * steps / (time.perf_counter() - t0)


def network_seconds_per_iteration(cfg: Any, obs_dim: int, act_dim: int, repeats: int = 3) -> float:
    """Median seconds of one iteration's network work alone: ``rollout_steps`` policy + value
    forward passes on N observations, then ``num_epochs x num_minibatches`` forward, backward
    and Adam steps of actor and critic on minibatches of ``N * rollout_steps / num_minibatches``."""
    import torch

    from worker.training.ppo.networks import Agent

    device = torch.device(cfg.device)
    agent = Agent(obs_dim, act_dim, cfg.actor_hidden, cfg.critic_hidden).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=1e-4)
    n, batch = cfg.num_envs, cfg.num_envs * cfg.rollout_steps
    minibatch = batch // cfg.num_minibatches
    obs_step = torch.randn(n, obs_dim, device=device)
    obs_mb = torch.randn(minibatch, obs_dim, device=device)
    actions_mb = torch.randn(minibatch, act_dim, device=device)
    times = []
    for _ in range(repeats + 1):  # the first repeat warms torch up
        t0 = time.perf_counter()
        with torch.no_grad():
            for _ in range(cfg.rollout_steps):
                agent.distribution(obs_step).sample()
                agent.value(obs_step)
        for _ in range(cfg.num_epochs * cfg.num_minibatches):
            loss = -agent.log_prob(obs_mb, actions_mb).mean() + agent.value(obs_mb).square().mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])


def measure_preset(
    preset: str, args: argparse.Namespace, run_dir: Path, baseline_rates: list[float], nets: dict[str, Any]
) -> dict[str, float]:
    """PPO env steps/s of one preset over `args.rounds` rounds, each after a sim-alone round, and
    the networks-alone bound of its nets. Returns medians and the ratios."""
    import sim
    from worker.training.ppo import config_for_task, train_policy

    base = config_for_task(
        args.task,
        preset,
        num_envs=args.num_envs,
        seed=args.seed,
        checkpoint_every=10**9,
        eval_episodes=0,
        device=args.device,
        sim_backend=args.backend,
        sim_device=args.sim_device,
        **nets,
    )
    steps_per_round = base.rollout_steps * args.iterations
    iteration_rows: list[dict[str, Any]] = []
    for r in range(args.rounds):
        baseline_rates.append(
            sim_steps_per_s(
                args.task, args.num_envs, steps_per_round, args.seed + r, args.backend, args.sim_device
            )
        )
        cfg = dataclasses.replace(base, total_iterations=(r + 1) * args.iterations)
        rows: list[dict[str, Any]] = []
        train_policy(cfg, run_dir / preset, on_metrics=rows.append)
        iteration_rows += rows[1:] if r == 0 else rows  # the very first iteration warms torch up
        print(
            f"{preset} round {r}: sim {baseline_rates[-1]:.0f} steps/s, PPO "
            f"{statistics.median(x['env_steps_per_s'] for x in rows):.0f} steps/s",
            file=sys.stderr,
        )
    probe = sim.make(args.task, num_envs=1, seed=args.seed)
    network_s = network_seconds_per_iteration(base, probe.obs_dim, probe.act_dim)
    baseline = statistics.median(baseline_rates)
    sec_per_iter = statistics.median(x["iteration_s"] for x in iteration_rows)
    batch = base.num_envs * base.rollout_steps
    ppo = batch / sec_per_iter
    bound = batch / (batch / baseline + network_s)
    print(
        f"{preset}: nets {list(base.actor_hidden)}, N={base.num_envs} x {base.rollout_steps} steps; "
        f"PPO {ppo:.1f} env steps/s, {sec_per_iter:.3f} s per iteration (collect "
        f"{statistics.median(x['collect_s'] for x in iteration_rows):.3f} s, update "
        f"{statistics.median(x['update_s'] for x in iteration_rows):.3f} s); networks alone "
        f"{network_s:.3f} s per iteration, so at most {bound:.1f} env steps/s; "
        f"PPO / bound {ppo / bound:.3f}, PPO / sim {ppo / baseline:.3f}"
    )
    return {"ppo": ppo, "bound": bound, "network_s": network_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="HandOver")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=3, help="PPO iterations per round")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (1: robust on a shared machine; sim keeps its own pool)",
    )
    ap.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=None,
        help="actor and critic hidden sizes for every preset (default: each preset's own)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default="cpu", help="torch device of the networks: cpu, cuda, cuda:N")
    ap.add_argument("--backend", choices=("mujoco", "warp"), default="mujoco", help="the envs' physics")
    ap.add_argument("--sim-device", default="cuda", help="the Warp device of --backend warp")
    args = ap.parse_args()

    import torch

    import sim

    torch.set_num_threads(args.threads)
    tasks = sim.list_tasks()
    if args.task not in tasks:
        raise SystemExit(f"task {args.task!r} is not registered (sim.list_tasks() = {tasks})")

    run_dir = Path(tempfile.mkdtemp(prefix="ppo_bench_"))
    nets = {"actor_hidden": tuple(args.hidden), "critic_hidden": tuple(args.hidden)} if args.hidden else {}
    baseline_rates: list[float] = []
    results = {
        preset: measure_preset(preset, args, run_dir, baseline_rates, nets) for preset in ("paper", "cpu")
    }
    baseline = statistics.median(baseline_rates)
    print(
        f"task {args.task}, N={args.num_envs}, torch threads {args.threads}, networks on {args.device}, "
        f"physics {args.backend}" + (f" on {args.sim_device}" if args.backend == "warp" else "")
    )
    print(f"sim stepping alone (random actions): {baseline:.1f} env steps/s")
    paper, cpu = results["paper"], results["cpu"]
    print(
        json.dumps(
            {
                "metric": "ppo_env_steps_per_s_vs_network_bound",
                "value": round(paper["ppo"], 2),
                "baseline": round(paper["bound"], 2),
                "ratio": round(paper["ppo"] / paper["bound"], 4),
                "unit": "env_steps/s",
                "sim_env_steps_per_s": round(baseline, 2),
                "paper_ratio_to_sim": round(paper["ppo"] / baseline, 4),
                "cpu_preset_env_steps_per_s": round(cpu["ppo"], 2),
                "cpu_preset_ratio_to_bound": round(cpu["ppo"] / cpu["bound"], 4),
                "cpu_preset_ratio_to_sim": round(cpu["ppo"] / baseline, 4),
            }
        )
    )


if __name__ == "__main__":
    main()
