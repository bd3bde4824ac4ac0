from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from server.config import PLACEHOLDER_SECRET, Settings


def test_production_refuses_the_placeholder_secret():
    with pytest.raises(ValidationError, match="DEXPREFS_SECRET_KEY is the placeholder"):
        Settings(environment="production", secret_key=PLACEHOLDER_SECRET)


def test_environment_prefix_is_read(monkeypatch, tmp_path):
    monkeypatch.setenv("DEXPREFS_LEASE_SECONDS", "77")
    monkeypatch.setenv("DEXPREFS_LABELS_PER_PAIR", "3")
    monkeypatch.setenv("DEXPREFS_ARTIFACTS_DIR", str(tmp_path / "a"))
    settings = Settings(secret_key="x" * 40)
    assert (settings.lease_seconds, settings.labels_per_pair) == (77, 3)
    assert settings.artifacts_dir == tmp_path / "a"


PATH_SETTINGS = (
    "DEXPREFS_DATA_DIR",
    "DEXPREFS_DATABASE_URL",
    "DEXPREFS_BROKER_URL",
    "DEXPREFS_RESULT_BACKEND",
    "DEXPREFS_ARTIFACTS_DIR",
    "DEXPREFS_SECRET_KEY",
)


def test_defaults_are_embedded(monkeypatch, tmp_path):
    for name in PATH_SETTINGS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    settings = Settings(secret_key="x" * 40)
    assert settings.database_url.startswith("sqlite:///")
    assert settings.broker_url.startswith("sqla+sqlite:///")
    assert settings.result_backend.startswith("db+sqlite:///")


def test_default_paths_resolve_under_one_created_data_dir_whatever_the_working_directory(
    monkeypatch, tmp_path
):
    for name in PATH_SETTINGS:
        monkeypatch.delenv(name, raising=False)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    data = tmp_path / "elsewhere" / "var"
    assert not data.exists()

    settings = Settings()
    assert settings.data_dir == data and settings.data_dir.is_absolute() and data.is_dir()
    assert settings.database_url == f"sqlite:///{data}/dexprefs.db"
    assert settings.broker_url == f"sqla+sqlite:///{data}/broker.db"
    assert settings.result_backend == f"db+sqlite:///{data}/results.db"
    assert settings.artifacts_dir == data / "artifacts"
    assert (data / "secret_key").read_text().strip() == settings.secret_key

    # The paths stay where they were resolved when the process moves on (a worker, uvicorn).
    monkeypatch.chdir(tmp_path)
    from sqlalchemy import create_engine, text

    engine = create_engine(settings.database_url)
    with engine.connect() as connection:
        assert connection.execute(text("SELECT 1")).scalar() == 1
    engine.dispose()
    assert (data / "dexprefs.db").is_file() and not (tmp_path / "var").exists()


def test_a_relative_data_dir_from_the_environment_is_made_absolute_and_created(monkeypatch, tmp_path):
    for name in PATH_SETTINGS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DEXPREFS_DATA_DIR", "state/dexprefs")
    settings = Settings(secret_key="x" * 40)
    assert settings.data_dir == tmp_path / "state" / "dexprefs" and settings.data_dir.is_dir()
    assert settings.database_url == f"sqlite:///{tmp_path}/state/dexprefs/dexprefs.db"


def test_explicit_urls_and_folders_are_left_alone(monkeypatch, tmp_path):
    for name in PATH_SETTINGS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    settings = Settings(
        secret_key="x" * 40,
        database_url="sqlite:///relative.db",
        broker_url="memory://",
        result_backend="cache+memory://",
        artifacts_dir=Path("files"),
    )
    assert (settings.database_url, settings.broker_url, settings.result_backend) == (
        "sqlite:///relative.db",
        "memory://",
        "cache+memory://",
    )
    assert settings.artifacts_dir == Path("files")
    assert not (tmp_path / "var").exists()  # nothing uses the data dir, so it is not made


def test_development_gets_a_random_persistent_secret(tmp_path):
    first = Settings(data_dir=tmp_path / "var")
    second = Settings(data_dir=tmp_path / "var")
    assert first.secret_key != PLACEHOLDER_SECRET and len(first.secret_key) >= 40
    assert first.secret_key == second.secret_key
    assert (tmp_path / "var" / "secret_key").read_text().strip() == first.secret_key


def test_out_of_range_values_are_refused():
    with pytest.raises(ValidationError, match="lease_seconds"):
        Settings(secret_key="x" * 40, lease_seconds=0)
