"""``dexprefs train``: a real HandOver run at a tiny budget, its curve files, resume and refusals."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from worker.training.ppo.curve import CURVE_COLUMNS, CurveWriter

TINY = ["--set", "actor_hidden=[32]", "--set", "critic_hidden=[32]", "--set", "num_envs=16"]


@pytest.fixture
def cli():
    from dexprefs.cli import app

    runner = CliRunner()
    return lambda *args: runner.invoke(app, ["train", *args])


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_train_writes_its_curve_and_resumes_where_it_stopped(cli, tmp_path):
    out = tmp_path / "run"
    common = [
        "--task",
        "HandOver",
        "--seed",
        "3",
        "--out",
        str(out),
        "--eval-every",
        "256",
        "--eval-episodes",
        "4",
    ]
    first = cli(*common, "--env-steps", "300", *TINY)  # 16 envs x 8 steps: 3 iterations cover 300
    assert first.exit_code == 0, first.output
    summary = json.loads(first.stdout.strip().splitlines()[-1])
    assert (summary["iterations"], summary["env_steps"], summary["preset"]) == (3, 384, "cpu")
    rows = _rows(out / "curve.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert [int(r["global_step"]) for r in rows] == [128, 256, 384]
    # checkpoint_every = round(256 / 128) = 2: iterations 2 and 3 (the last) are evaluated, 1 is not
    assert [bool(r["eval_success_rate"]) for r in rows] == [False, True, True]
    assert 0.0 <= float(rows[-1]["eval_success_rate"]) <= 1.0 and float(rows[-1]["eval_return"]) > 0
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    config = json.loads((out / "checkpoints" / "iter_000003" / "config.json").read_text())
    assert (config["actor_hidden"], config["adaptive_lr"], config["seed"]) == ([32], False, 3)

    # --out alone continues the run as it was started; a bigger budget trains on from iteration 4.
    again = cli("--out", str(out), "--env-steps", "640")
    assert again.exit_code == 0, again.output
    assert "resuming" in again.output
    rows = _rows(out / "curve.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4, 5]
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls)  # training time adds up across the resume

    # A later --set adds to the run's own overrides instead of replacing them.
    annealed = cli("--out", str(out), "--env-steps", "768", "--set", "anneal_lr=true")
    assert annealed.exit_code == 0, annealed.output
    config = json.loads((out / "checkpoints" / "iter_000006" / "config.json").read_text())
    assert (config["anneal_lr"], config["actor_hidden"], config["num_envs"]) == (True, [32], 16)


def test_curve_writer_drops_rows_a_resume_will_redo(tmp_path):
    curve = CurveWriter(tmp_path / "curve.csv")
    for i in range(1, 6):
        curve.append({"iteration": i, "global_step": 512 * i, "wall_s": 1.5 * i, "kl": float("nan")})
    assert curve.truncate_after(3) == pytest.approx(4.5)
    rows = curve.rows()
    assert [r["iteration"] for r in rows] == ["1", "2", "3"]
    assert list(rows[0]) == list(CURVE_COLUMNS) and rows[0]["kl"] == ""  # non-finite -> empty
    curve.append({"iteration": 4, "global_step": 2048, "wall_s": 6.0})
    assert [r["iteration"] for r in curve.rows()] == ["1", "2", "3", "4"]
    assert CurveWriter(tmp_path / "none.csv").truncate_after(0) == 0.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--task", "NoSuchTask", "--env-steps", "10"], "--task: unknown task 'NoSuchTask'"),
        (["--task", "HandOver", "--env-steps", "10", "--preset", "gpu"], "--preset: one of cpu, paper"),
        (["--task", "HandOver", "--env-steps", "10", "--set", "num_env=8"], "num_env"),
        (["--task", "HandOver", "--env-steps", "10", "--set", "seed=3"], "--set seed: use the command's own"),
        (["--task", "HandOver", "--env-steps", "10", "--set", "lr"], "expected KEY=VALUE"),
        (["--task", "HandOver"], "--env-steps is required"),
        (["--env-steps", "10"], "--task is required"),
        (
            ["--task", "HandOver", "--env-steps", "10", "--set", "lr_max=1e-6"],
            "lr_min (1e-05) must be <= lr_max",
        ),
        (
            ["--task", "HandOver", "--env-steps", "10", "--set", "noise_std_from_start=true"],
            "--set noise_std_from_start: holds a start checkpoint's action std; give --init-from",
        ),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_them(cli, tmp_path, args, needle):
    result = cli(*args, "--out", str(tmp_path / "never"))
    assert result.exit_code == 2, result.output
    assert needle in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()


def _weights(checkpoint: Path) -> dict[str, np.ndarray]:
    from safetensors.numpy import load_file

    return load_file(str(checkpoint / "model.safetensors"))


def test_init_from_starts_a_new_run_from_a_trained_policy_and_keeps_it_on_resume(cli, tmp_path):
    base = ["--task", "HandOver", "--eval-every", "128", "--eval-episodes", "0", *TINY]
    parent = tmp_path / "parent"
    assert cli(*base, "--seed", "1", "--env-steps", "256", "--out", str(parent)).exit_code == 0
    parent_last = parent / "checkpoints" / "iter_000002"
    # lr ~0: the child's weights after one update are the parent's (Adam moves each by <= ~lr).
    frozen = ["--set", "adaptive_lr=false", "--set", "learning_rate=1e-12"]
    child = tmp_path / "child"
    run = cli(
        *base, *frozen, "--seed", "2", "--env-steps", "128", "--out", str(child), "--init-from", str(parent)
    )
    assert run.exit_code == 0, run.output
    assert json.loads((child / "run.json").read_text())["init_from"] == str(parent_last.resolve())
    started, parents = _weights(child / "checkpoints" / "iter_000001"), _weights(parent_last)
    assert started.keys() == parents.keys()
    for name, value in parents.items():
        if not name.startswith("obs_norm."):
            np.testing.assert_allclose(started[name], value, atol=1e-6, err_msg=name)
    # The running observation statistics go on from the parent's: 128 more observations.
    assert float(started["obs_norm.count"]) == pytest.approx(float(parents["obs_norm.count"]) + 128)
    fresh = tmp_path / "fresh"
    assert cli(*base, *frozen, "--seed", "2", "--env-steps", "128", "--out", str(fresh)).exit_code == 0
    assert not np.allclose(
        _weights(fresh / "checkpoints" / "iter_000001")["actor.0.weight"], parents["actor.0.weight"]
    )

    # Other networks than the parent's: refused in one line naming the field.
    wider = cli(*base, "--set", "actor_hidden=[64]", "--env-steps", "128", "--out", str(tmp_path / "wider"),
                "--init-from", str(parent))  # fmt: skip
    assert wider.exit_code == 2 and "actor_hidden" in wider.output, wider.output
    assert len(wider.output.strip().splitlines()) == 1

    # --out alone resumes the child from its own checkpoint, not from the parent again.
    again = cli("--out", str(child), "--env-steps", "256")
    assert again.exit_code == 0, again.output
    assert "resuming" in again.output
    np.testing.assert_allclose(
        _weights(child / "checkpoints" / "iter_000002")["actor.0.weight"],
        parents["actor.0.weight"],
        atol=1e-6,
    )


@pytest.mark.parametrize(
    ("make_start", "needle"),
    [
        (lambda tmp: tmp / "missing", "is not a folder"),
        (lambda tmp: tmp, "is neither a checkpoint"),
    ],
)
def test_init_from_refuses_what_is_not_a_policy_in_one_line(cli, tmp_path, make_start, needle):
    start = make_start(tmp_path)
    out = tmp_path / "never"
    result = cli("--task", "HandOver", "--env-steps", "10", "--out", str(out), "--init-from", str(start))
    assert result.exit_code == 2, result.output
    assert needle in result.output and "--init-from" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (out / "checkpoints").exists()
