"""``dexprefs doctor``: every part of the machine checked by using it, exit 1 when a required one fails."""

from __future__ import annotations

import json

import pytest
import torch
from typer.testing import CliRunner

from dexprefs.doctor_cli import _guarded


def _doctor(*args: str):
    from dexprefs.cli import app
    from server.config import get_settings

    get_settings.cache_clear()
    return CliRunner().invoke(app, ["doctor", *args])


@pytest.fixture
def checks():
    def by_name(result) -> dict[str, dict]:
        report = json.loads(result.stdout.strip().splitlines()[-1])
        return {c["name"]: c for c in report["checks"]} | {"_ok": report["ok"]}

    return by_name


def test_a_migrated_setup_passes_and_names_what_it_runs_on(settings_env, checks):
    from server.migrate import head_revision

    result = _doctor("--json")
    assert result.exit_code == 0, result.output
    found = checks(result)
    assert found["_ok"] is True
    assert found["torch"]["detail"] == torch.__version__
    assert found["simulator"]["ok"] and "HandOver" in found["simulator"]["detail"]
    assert found["rendering"]["ok"] and found["video"]["ok"]
    assert found["database"]["ok"] and found["database"]["detail"].endswith(f"schema {head_revision()}")
    assert found["artifacts"]["ok"]
    cuda = "CUDA" in found["compute"]["detail"] and "no CUDA device" not in found["compute"]["detail"]
    assert cuda == torch.cuda.is_available()
    assert found["gpu packages"]["required"] is False
    # The gpu extra is a dev dependency, so the suite has the Warp backend; a GPU-less machine puts
    # the model on Warp's CPU device.
    warp = found["simulator warp"]
    assert warp["ok"] and warp["required"] is False, warp
    assert ("on cuda" if torch.cuda.is_available() else "on cpu") in warp["detail"]


def test_a_database_that_was_never_migrated_fails_the_check_without_creating_it(
    settings_env, monkeypatch, tmp_path
):
    missing = tmp_path / "nowhere" / "dexprefs.db"
    monkeypatch.setenv("DEXPREFS_DATABASE_URL", f"sqlite:///{missing}")
    result = _doctor()
    assert result.exit_code == 1, result.output
    assert result.output.strip().splitlines()[-1] == "required checks failed: database"
    assert "run dexprefs migrate" in result.output
    assert not missing.exists()


def test_an_unreachable_database_is_reported_with_its_error_and_the_rest_still_runs(
    settings_env, monkeypatch, checks
):
    monkeypatch.setenv("DEXPREFS_DATABASE_URL", "postgresql+psycopg://nobody:secret@127.0.0.1:9/none")
    result = _doctor("--json")
    assert result.exit_code == 1, result.output
    found = checks(result)
    assert found["_ok"] is False and not found["database"]["ok"]
    assert found["database"]["detail"].startswith("OperationalError")
    assert "secret" not in result.output
    assert found["simulator"]["ok"] and found["video"]["ok"]


def test_a_probe_that_raises_becomes_a_failed_check_naming_the_error():
    check = _guarded("thing", True, lambda: (True, str(1 / 0)))
    assert (check.ok, check.required) == (False, True)
    assert check.detail == "ZeroDivisionError: division by zero"
