"""``dexprefs evaluate``: which checkpoints it scores, that it reproduces a recorded evaluation on
the same episodes, its Wilson interval, and its refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dexprefs.evaluate_cli import wilson_interval
from worker.training.ppo.trainer import EVAL_SEED_OFFSET

TINY = ["--set", "actor_hidden=[32]", "--set", "critic_hidden=[32]", "--set", "num_envs=16"]


@pytest.fixture
def cli():
    from dexprefs.cli import app

    runner = CliRunner()
    return lambda *args: runner.invoke(app, list(args))


def _lines(stdout: str) -> list[dict]:
    return [json.loads(line) for line in stdout.strip().splitlines()]


def test_wilson_interval_matches_the_textbook_values() -> None:
    low, high = wilson_interval(8, 10)
    assert (round(low, 4), round(high, 4)) == (0.4902, 0.9433)
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and round(high, 4) == 0.2775
    low, high = wilson_interval(230, 256)
    assert low < 230 / 256 < high and high - low < 0.08
    with pytest.raises(ValueError):
        wilson_interval(0, 0)


@pytest.mark.slow
def test_evaluate_scores_the_best_recorded_checkpoints_and_reproduces_their_evaluation(
    cli, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    trained = cli(
        "train", "--task", "HandOver", "--seed", "1", "--out", str(run), "--env-steps", "512",
        "--eval-every", "128", "--eval-episodes", "4", *TINY,
    )  # fmt: skip
    assert trained.exit_code == 0, trained.output
    checkpoints = sorted((run / "checkpoints").glob("iter_*"))
    assert [c.name for c in checkpoints] == [f"iter_00000{i}" for i in (1, 2, 3, 4)]
    # Rank the checkpoints by hand: 2 and 4 best, so --best 2 must pick exactly those two.
    for checkpoint, rate in zip(checkpoints, (0.25, 0.75, 0.0, 0.5), strict=True):
        recorded = json.loads((checkpoint / "eval.json").read_text())
        (checkpoint / "eval.json").write_text(json.dumps({**recorded, "success_rate": rate}))

    picked = cli("evaluate", str(run), "--best", "2", "--episodes", "3", "--seed", "7")
    assert picked.exit_code == 0, picked.output
    *rows, best = _lines(picked.stdout)
    assert [Path(r["checkpoint"]).name for r in rows] == ["iter_000002", "iter_000004"]
    assert [r["recorded_success"] for r in rows] == [0.75, 0.5]
    for row in rows:
        assert row["episodes"] == 3 and row["seed"] == 7 and row["deterministic"] is True
        assert row["ci95"][0] <= row["success_rate"] <= row["ci95"][1]
        assert 0 < row["mean_length"] <= 75 and row["task"] == "HandOver"
    assert best["best"] in {r["checkpoint"] for r in rows}

    # The training evaluation's own episodes (the run's seed + 104729, 4 envs) give back its numbers.
    last = checkpoints[-1]
    same = cli("evaluate", str(last), "--episodes", "4", "--seed", str(1 + EVAL_SEED_OFFSET))
    assert same.exit_code == 0, same.output
    row = _lines(same.stdout)[0]
    trained_row = json.loads(trained.stdout.strip().splitlines()[-1])
    assert row["success_rate"] == trained_row["eval_success_rate"]
    assert row["mean_return"] == pytest.approx(trained_row["eval_return"], abs=1e-3)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda tmp: tmp / "missing", "does not exist"),
        (lambda tmp: tmp, "neither a checkpoint folder nor a run folder"),
    ],
)
def test_evaluate_refuses_a_path_without_checkpoints_with_one_line(cli, tmp_path: Path, make, needle) -> None:
    result = cli("evaluate", str(make(tmp_path)))
    assert result.exit_code == 2
    assert needle in result.output and "Traceback" not in result.output
