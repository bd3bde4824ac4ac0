"""``dexprefs train``: one PPO policy outside an iteration, with a live bar, resume and a learning curve.

It calls the workers' `train_policy`, so a policy trained here is the same artifact an iteration
makes: `OUT/checkpoints/iter_*/` (weights, optimiser, config, deterministic `eval.json`), plus
`OUT/curve.csv` and `OUT/curve.png`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from dexprefs.cli_support import console, fail

if TYPE_CHECKING:
    from worker.training.ppo.config import PPOConfig


RUN_FILE = "run.json"
"""The command's arguments, so `dexprefs train --out DIR` alone continues a run as it was started."""


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` strings -> dict; VALUE is JSON when it parses (3e-4, true, [256, 256]), else a string."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {pair!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def _start_checkpoint(init_from: Path, config: PPOConfig) -> Path:
    """The checkpoint folder `--init-from` names (itself, or a run folder's latest checkpoint), once
    it is known that a policy of `config` can start from it."""
    from server.artifacts import missing_checkpoint_files
    from worker.training.ppo.checkpoints import CONFIG_FILE, latest_checkpoint
    from worker.training.ppo.config import PPOConfig
    from worker.training.ppo.trainer import start_mismatch

    folder = init_from.resolve()
    if not folder.is_dir():
        raise fail(f"--init-from: {init_from} is not a folder", 2)
    if missing_checkpoint_files(folder):
        latest = latest_checkpoint(folder)
        if latest is None:
            missing = ", ".join(missing_checkpoint_files(folder))
            raise fail(
                f"--init-from: {init_from} is neither a checkpoint (it lacks {missing}) nor a run folder", 2
            )
        folder = latest
    mismatch = start_mismatch(PPOConfig.load_json(folder / CONFIG_FILE), config)
    if mismatch is not None:
        raise fail(f"--init-from: {init_from}: {mismatch}", 2)
    return folder


def train(
    task: Annotated[str | None, typer.Option(help="task name (sim.list_tasks())", show_default=False)] = None,
    env_steps: Annotated[
        int | None,
        typer.Option("--env-steps", min=1, help="env-step budget (N envs x 8 steps per iteration)"),
    ] = None,
    preset: Annotated[
        str, typer.Option(help="cpu (fast on a few cores) or paper (Bi-DexHands' PPO)")
    ] = "cpu",
    seed: Annotated[int, typer.Option(help="seeds torch, numpy and the envs")] = 0,
    out: Annotated[
        Path | None,
        typer.Option(help="run folder; an existing one is resumed [default: runs/TASK-PRESET-sSEED]"),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="KEY=VALUE", help="a PPOConfig override (repeatable), e.g. learning_rate=1e-3"
        ),
    ] = None,
    eval_every: Annotated[
        int, typer.Option(min=1, help="env steps between checkpoints, each evaluated deterministically")
    ] = 100_000,
    eval_episodes: Annotated[int, typer.Option(min=0, help="episodes per checkpoint evaluation")] = 64,
    threads: Annotated[int, typer.Option(min=1, help="torch threads (the sim keeps its own pool)")] = 1,
    init_from: Annotated[
        Path | None,
        typer.Option(
            "--init-from",
            help="start from this policy's weights and normaliser: a checkpoint folder, or a run folder "
            "(its latest checkpoint); the task and networks must match",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Train one policy on TASK for ENV_STEPS env steps; rerun the same command to resume after a kill.

    `--out DIR` alone continues a run as it was started; `--env-steps` then extends its budget and
    `--set` adds overrides (e.g. anneal_lr=true) on top of the run's own. `--init-from` fine-tunes
    a trained policy on the task reward alone (an iteration's task-only fine-tune, outside one).

    Writes OUT/curve.csv (one row per iteration: training return and success over the last 100
    episodes, deterministic eval at each checkpoint) and OUT/curve.png (with Bi-DexHands' PPO
    return for HandOver and CatchUnderarm on the same axes).
    """
    import torch

    import sim
    from worker.training.ppo.checkpoints import latest_checkpoint, load_checkpoint
    from worker.training.ppo.config import PRESETS, config_for_task
    from worker.training.ppo.curve import CurveWriter, plot_curves
    from worker.training.ppo.trainer import train_policy

    run_file = out / RUN_FILE if out is not None else None
    if run_file is not None and run_file.exists() and task is None:
        saved_args = json.loads(run_file.read_text())
        task, preset, seed = saved_args["task"], saved_args["preset"], saved_args["seed"]
        env_steps = env_steps or saved_args["env_steps"]
        set_ = [*saved_args["set"], *(set_ or [])]  # a new --set adds to the run's, and wins per key
        eval_every, eval_episodes = saved_args["eval_every"], saved_args["eval_episodes"]
        init_from = Path(saved_args["init_from"]) if saved_args.get("init_from") else None
    if task is None:
        raise fail("--task is required (or --out of an existing run to resume it)", 2)
    if env_steps is None:
        raise fail("--env-steps is required", 2)
    if task not in sim.list_tasks():
        raise fail(f"--task: unknown task {task!r}; known: {', '.join(sim.list_tasks())}", 2)
    if preset not in PRESETS:
        raise fail(f"--preset: one of {', '.join(sorted(PRESETS))}, got {preset!r}", 2)
    try:
        overrides = parse_overrides(set_ or [])
        for key in ("task", "seed", "total_iterations", "checkpoint_every", "eval_episodes"):
            if key in overrides:
                raise ValueError(f"--set {key}: use the command's own option")
        probe = config_for_task(task, preset, **overrides)
        checkpoint_every = max(1, round(eval_every / probe.batch_size))
        config = config_for_task(
            task,
            preset,
            env_steps=env_steps,
            seed=seed,
            checkpoint_every=checkpoint_every,
            eval_episodes=eval_episodes,
            **overrides,
        )
    except (TypeError, ValueError) as exc:
        raise fail(str(exc).splitlines()[0], 2) from None
    start_checkpoint = _start_checkpoint(init_from, config) if init_from is not None else None
    if config.noise_std_from_start and start_checkpoint is None:
        raise fail("--set noise_std_from_start: holds a start checkpoint's action std; give --init-from", 2)

    out = out or Path("runs") / f"{task}-{preset}-s{seed}"
    out.mkdir(parents=True, exist_ok=True)
    args = {
        "task": task, "preset": preset, "seed": seed, "env_steps": env_steps, "set": set_ or [],
        "eval_every": eval_every, "eval_episodes": eval_episodes,
        "init_from": str(start_checkpoint) if start_checkpoint is not None else None,
    }  # fmt: skip
    (out / RUN_FILE).write_text(json.dumps(args, indent=2))

    curve = CurveWriter(out / "curve.csv")
    resume = latest_checkpoint(out)
    done_iterations = load_checkpoint(resume, with_optimizer=False).iteration if resume is not None else 0
    wall_before = curve.truncate_after(done_iterations)
    if resume is not None:
        console.print(f"resuming {out} after iteration {done_iterations} ({resume.name})")
    torch.set_num_threads(threads)

    started = time.perf_counter()
    pending: dict[str, Any] = {}
    written: set[int] = set()
    latest: dict[str, Any] = {"eval": None}

    def on_metrics(row: dict[str, Any]) -> None:
        pending.clear()
        pending.update(row)
        pending["wall_s"] = wall_before + time.perf_counter() - started

    def write_pending() -> None:
        if pending and int(pending["iteration"]) not in written:
            curve.append(pending)
            written.add(int(pending["iteration"]))

    def on_checkpoint(_path: Path, evaluation: Any) -> None:
        if evaluation is not None:
            pending["eval_success_rate"] = evaluation.success_rate
            pending["eval_return"] = evaluation.mean_return
            latest["eval"] = evaluation.success_rate
        write_pending()
        plot_curves({f"{task} {preset} seed {seed}": curve.rows()}, task, out / "curve.png")

    def fmt(value: Any, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("steps {task.fields[steps]}"),
        TextColumn("{task.fields[sps]} steps/s"),
        TextColumn("return {task.fields[ret]}"),
        TextColumn("success {task.fields[succ]}"),
        TextColumn("eval {task.fields[eval]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console) as bar:
        bar_id = bar.add_task(
            f"{task} {preset} s{seed}", total=config.total_iterations, completed=done_iterations,
            steps="-", sps="-", ret="-", succ="-", eval="-",
        )  # fmt: skip

        def on_progress(current: int, total: int) -> None:
            write_pending()
            bar.update(
                bar_id,
                completed=current,
                steps=f"{pending.get('global_step', 0) / 1e6:.2f}M",
                sps=fmt(pending.get("env_steps_per_s"), ".0f"),
                ret=fmt(pending.get("episode_return"), ".1f"),
                succ=fmt(pending.get("success_rate"), ".2f"),
                eval=fmt(latest["eval"], ".2f"),
            )

        try:
            result = train_policy(
                config,
                out,
                init_from=start_checkpoint,
                on_metrics=on_metrics,
                on_progress=on_progress,
                on_checkpoint=on_checkpoint,
            )
        except ValueError as exc:  # a resume whose saved config disagrees on the networks or envs
            raise fail(str(exc).splitlines()[0], 2) from None
    rows = curve.rows()
    plot_curves({f"{task} {preset} seed {seed}": rows}, task, out / "curve.png")
    evals = [r for r in rows if r["eval_success_rate"]]
    last_eval = evals[-1] if evals else None
    summary = {
        "task": task,
        "preset": preset,
        "seed": seed,
        "iterations": result.iteration,
        "env_steps": int(float(rows[-1]["global_step"])) if rows else 0,
        "wall_s": round(float(rows[-1]["wall_s"]), 1) if rows else 0.0,
        "eval_success_rate": float(last_eval["eval_success_rate"]) if last_eval else None,
        "eval_return": float(last_eval["eval_return"]) if last_eval else None,
        "out": str(out),
    }
    print(json.dumps(summary))
