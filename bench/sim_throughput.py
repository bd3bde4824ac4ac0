"""Batched env steps/s of `sim.make` against `mujoco.rollout` stepping the same model.

For HandOver and CatchUnderarm (or the ``--task`` list: any registered task) at N = 64 under uniform
random actions:
- env: `VecEnv.step` (physics, observation, reward, success and auto-resets included);
- baseline: `mujoco.rollout.Rollout` with the same thread count, called once per control step
  with ``nstep = 2`` substeps, on exactly the states the env stepped from and the same controls,
  so both do the same physics; the ratio is what the env adds.
The two are timed step by step, back to back in alternating order (`time_paired`), since the
machine is shared and its load changes by the second.

With ``--backend warp [--device cuda] --num-envs 1024,4096``: `sim.make(..., backend="warp")` on
HandOver at each size against the C backend's `sim.make` at the same size, both whole env steps
under the same random actions, after a warm-up that builds Warp's kernels (minutes when cold).

Usage: ``python bench/sim_throughput.py [--task T,...] [--num-envs 64] [--steps 200] [--repeats 3]
[--threads N] [--backend mujoco|warp] [--device D]``. The last line is one JSON object ``{"metric", "value",
"baseline", "ratio", "unit"}`` (for warp: at the largest size).
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import mujoco.rollout
import numpy as np

import sim
from sim.vec import VecEnv, default_threads

TASKS = ("HandOver", "CatchUnderarm")
"""The default ``--task`` list."""


def time_paired(env: VecEnv, actions: np.ndarray, nthread: int, seed: int) -> tuple[float, float]:
    """Seconds spent in env steps and in the matching `mujoco.rollout` calls, measured step by step.

    Before each env step the env's states are recorded; the baseline then advances those same states
    with the same controls (2 substeps). Timing the two back to back, in alternating order, makes the
    comparison robust to the load of a shared machine.
    """
    m, n, substeps = env.model, env.num_envs, env.task.config.substeps
    controls = [np.repeat(env.task.actions_to_ctrl(a)[:, None], substeps, axis=1) for a in actions]
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    models = [m] * n
    record = np.zeros_like(env._states)
    out_state = np.zeros((n, substeps, record.shape[-1]))
    out_sens = np.zeros((n, substeps, m.nsensordata))
    spec = int(mujoco.mjtState.mjSTATE_CTRL.value)
    env_t = base_t = 0.0
    env.reset(seed=seed)
    with mujoco.rollout.Rollout(nthread=nthread if nthread > 1 else 0) as rollout:

        def baseline(t: int) -> float:
            t0 = time.perf_counter()
            rollout.rollout(
                models, datas, record, controls[t], control_spec=spec, skip_checks=True, nstep=substeps,
                state=out_state, sensordata=out_sens,
            )  # fmt: skip
            return time.perf_counter() - t0

        for t, a in enumerate(actions):
            np.copyto(record, env._states)
            if t % 2:
                base_t += baseline(t)
            t0 = time.perf_counter()
            env.step(a)
            env_t += time.perf_counter() - t0
            if not t % 2:
                base_t += baseline(t)
    return env_t, base_t


def env_steps_per_s(env: VecEnv, actions: np.ndarray) -> float:
    """Whole env steps per second over ``actions [steps, N, act_dim]``, after one untimed step."""
    env.step(actions[0])
    started = time.perf_counter()
    for a in actions:
        env.step(a)
    return actions.shape[0] * env.num_envs / (time.perf_counter() - started)


def warp_main(sizes: list[int], steps: int, threads: int, device: str) -> None:
    """The Warp backend against the C backend on HandOver, at each size; JSON at the largest."""
    rates: dict[int, tuple[float, float]] = {}
    for n in sizes:
        warp_env = sim.make("HandOver", num_envs=n, seed=0, backend="warp", device=device)
        c_env = sim.make("HandOver", num_envs=n, seed=0, nthread=threads)
        actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, c_env.act_dim))
        started = time.perf_counter()
        warp_env.step(actions[0])
        warm_up = time.perf_counter() - started
        rates[n] = (env_steps_per_s(warp_env, actions), env_steps_per_s(c_env, actions))
        warp_env.close()
        c_env.close()
        print(
            f"HandOver: N={n} warp on {device} {rates[n][0]:,.0f} env steps/s (first step {warm_up:.1f} s), "
            f"C backend with {threads} threads {rates[n][1]:,.0f} env steps/s, ratio {rates[n][0] / rates[n][1]:.2f}"
        )
    n = max(sizes)
    value, baseline = rates[n]
    print(
        json.dumps(
            {
                "metric": f"sim_env_steps_per_s_warp_{device}_N{n}_HandOver",
                "value": round(value, 1),
                "baseline": round(baseline, 1),
                "ratio": round(value / baseline, 3),
                "unit": "env_steps/s",
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--task", default=",".join(TASKS), help="comma-separated task names (C backend)")
    parser.add_argument("--num-envs", default="64", help="one size, or several comma-separated (warp)")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=default_threads())
    parser.add_argument("--backend", choices=("mujoco", "warp"), default="mujoco")
    parser.add_argument("--device", default="cuda", help="the Warp device for --backend warp")
    args = parser.parse_args()
    try:
        sizes = [int(size) for size in args.num_envs.split(",")]
    except ValueError:
        parser.error(f"--num-envs: sizes are comma-separated integers, got {args.num_envs!r}")
    if args.backend == "warp":
        warp_main(sizes, args.steps, args.threads, args.device)
        return
    if len(sizes) != 1:
        parser.error("--num-envs takes one size for the C backend's comparison with mujoco.rollout")
    tasks = [t for t in args.task.split(",") if t]
    unknown = [t for t in tasks if t not in sim.list_tasks()]
    if unknown or not tasks:
        parser.error(f"--task: unknown {unknown or tasks}; registered: {', '.join(sim.list_tasks())}")
    n, steps = sizes[0], args.steps
    total_env_t = total_base_t = 0.0
    for name in tasks:
        env = sim.make(name, num_envs=n, seed=0, nthread=args.threads)
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1.0, 1.0, (steps, n, env.act_dim))
        time_paired(env, actions[:10], args.threads, seed=0)  # warm up
        e = b = 0.0
        for rep in range(args.repeats):
            de, db = time_paired(env, actions, args.threads, seed=rep)
            e, b = e + de, b + db
        env.close()
        total_env_t += e
        total_base_t += b
        print(
            f"{name}: N={n} threads={args.threads} env {args.repeats * n * steps / e:,.0f} steps/s, "
            f"mujoco.rollout {args.repeats * n * steps / b:,.0f} steps/s, ratio {b / e:.3f}"
        )
    value = len(tasks) * args.repeats * n * steps / total_env_t
    baseline = len(tasks) * args.repeats * n * steps / total_base_t
    print(
        json.dumps(
            {
                "metric": f"sim_env_steps_per_s_N{n}_{'_'.join(tasks)}",
                "value": round(value, 1),
                "baseline": round(baseline, 1),
                "ratio": round(value / baseline, 3),
                "unit": "env_steps/s",
            }
        )
    )


if __name__ == "__main__":
    main()
