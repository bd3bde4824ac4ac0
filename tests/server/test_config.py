from __future__ import annotations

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


def test_defaults_are_embedded(monkeypatch):
    for name in ("DEXPREFS_DATABASE_URL", "DEXPREFS_BROKER_URL"):
        monkeypatch.delenv(name, raising=False)
    settings = Settings(secret_key="x" * 40)
    assert settings.database_url.startswith("sqlite:///") and "var" in settings.database_url
    assert settings.broker_url.startswith("sqla+sqlite:///")


def test_development_gets_a_random_persistent_secret(tmp_path):
    first = Settings(artifacts_dir=tmp_path / "var" / "artifacts")
    second = Settings(artifacts_dir=tmp_path / "var" / "artifacts")
    assert first.secret_key != PLACEHOLDER_SECRET and len(first.secret_key) >= 40
    assert first.secret_key == second.secret_key
    assert (tmp_path / "var" / "secret_key").read_text().strip() == first.secret_key


def test_out_of_range_values_are_refused():
    with pytest.raises(ValidationError, match="lease_seconds"):
        Settings(secret_key="x" * 40, lease_seconds=0)
