"""``dexprefs evaluate``: score saved PPO checkpoints again on more, fresh episodes.

A run's checkpoint evaluations (`eval.json`, 64 episodes during `dexprefs train`) reuse the same
episodes at every checkpoint (seed: the run's seed + 104729), and picking the best of 30 of them
favours a lucky one. This command re-evaluates a checkpoint, or the best checkpoints of a run by their recorded evaluation,
on a separate seed and as many episodes as asked, and prints each success rate with its 95 %
Wilson interval. It writes nothing into the run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from dexprefs.cli_support import console, fail


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / n`` (95 % at z = 1.96)."""
    if n < 1:
        raise ValueError("n must be >= 1")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def checkpoints_to_evaluate(path: Path, best: int) -> list[Path]:
    """``path`` itself when it is a checkpoint folder; for a run folder, its ``best`` checkpoints
    by recorded eval success (the later one first among equals), oldest first."""
    from worker.training.ppo.checkpoints import list_checkpoints, read_eval

    if (path / "state.json").is_file():
        return [path]
    found = list_checkpoints(path)
    if not found:
        raise ValueError(f"{path} is neither a checkpoint folder nor a run folder with checkpoints")
    scored = [(float((read_eval(p) or {}).get("success_rate", -1.0)), p) for p in found]
    ranked = sorted(scored, key=lambda item: (item[0], item[1].name), reverse=True)[:best]
    return sorted(p for _, p in ranked)


def evaluate(
    path: Annotated[Path, typer.Argument(help="a checkpoint folder, or a `dexprefs train` run folder")],
    episodes: Annotated[int, typer.Option(min=1, max=4096, help="episodes per checkpoint")] = 256,
    seed: Annotated[
        int, typer.Option(min=0, help="episode seed; a run's own evaluations use its seed + 104729")
    ] = 2027,
    best: Annotated[
        int, typer.Option(min=1, help="for a run folder: how many of its best-evaluated checkpoints")
    ] = 3,
    sampled: Annotated[bool, typer.Option(help="sample actions instead of the mean action")] = False,
) -> None:
    """Re-evaluate checkpoints on fresh episodes; one JSON line per checkpoint, then the best.

    Each line: checkpoint, env steps, the recorded evaluation (success over its episodes), and the
    new success rate with its 95 % Wilson interval, mean return and mean episode length.
    """
    import torch

    from worker.training.ppo.checkpoints import load_checkpoint, read_eval
    from worker.training.ppo.collect import evaluate_policy

    if not path.exists():
        raise fail(f"PATH: {path} does not exist", code=2)
    try:
        chosen = checkpoints_to_evaluate(path, best)
    except ValueError as exc:
        raise fail(f"PATH: {exc}", code=2) from None
    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []
    columns = (TextColumn("[bold]evaluate"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        bar_id = bar.add_task("evaluate", total=len(chosen))
        for checkpoint in chosen:
            saved = load_checkpoint(checkpoint, with_optimizer=False)
            saved.agent.eval()
            result = evaluate_policy(
                saved.agent, saved.config.task, episodes, threshold=1.0, seed=seed, deterministic=not sampled
            )
            successes = round(result.success_rate * episodes)
            low, high = wilson_interval(successes, episodes)
            recorded = read_eval(checkpoint) or {}
            row = {
                "checkpoint": str(checkpoint),
                "task": saved.config.task,
                "env_steps": int(saved.state.get("global_step", 0)),
                "recorded_success": recorded.get("success_rate"),
                "recorded_episodes": recorded.get("episodes"),
                "success_rate": result.success_rate,
                "ci95": [round(low, 4), round(high, 4)],
                "episodes": episodes,
                "seed": seed,
                "deterministic": not sampled,
                "mean_return": round(result.mean_return, 3),
                "mean_length": round(result.mean_length, 2),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            bar.advance(bar_id)
    top = max(rows, key=lambda r: (r["success_rate"], r["env_steps"]))
    print(json.dumps({"best": top["checkpoint"], "success_rate": top["success_rate"], "ci95": top["ci95"]}))
