"""``dexprefs iteration start / status / cancel`` against the test database."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner


@pytest.fixture
def cli(settings_env):
    from dexprefs.cli import app

    runner = CliRunner()
    return lambda *args: runner.invoke(app, list(args))


def test_start_status_cancel(cli, tmp_path):
    config = tmp_path / "iteration.json"
    config.write_text(json.dumps({"tasks": ["HandOver"], "seeds_per_task": 2, "pairs_per_batch": 4}))
    started = cli("iteration", "start", "--config", str(config))
    assert started.exit_code == 0, started.output
    iteration_id = int(started.stdout.strip().splitlines()[-1])

    shown = cli("iteration", "status", str(iteration_id))
    assert shown.exit_code == 0, shown.output
    assert "training_policies" in shown.output and "0/4" in shown.output and "created" in shown.output

    assert cli("iteration", "cancel", str(iteration_id)).exit_code == 0
    again = cli("iteration", "cancel", str(iteration_id))
    assert again.exit_code == 1 and "already cancelled" in again.output
    assert "not exist" in cli("iteration", "status", "999").output


def test_a_bad_config_names_the_field(cli, tmp_path):
    config = tmp_path / "iteration.toml"
    config.write_text('tasks = ["HandOver"]\nseeds_per_task = 1\n[ppo]\nnum_env = 8\n')
    result = cli("iteration", "start", "--config", str(config))
    assert result.exit_code == 1
    assert "seeds_per_task" in result.output and "num_env" in result.output
