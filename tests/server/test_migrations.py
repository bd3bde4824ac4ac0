from __future__ import annotations

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect

from server.db.base import Base
from server.migrate import alembic_config, downgrade, upgrade

EXPECTED_TABLES = {
    "user_account",
    "iteration",
    "policy",
    "checkpoint",
    "training_metric",
    "trajectory",
    "batch",
    "pair",
    "lease",
    "label",
    "reward_model",
    "job",
    "alembic_version",
}


def test_migrations_build_every_table_of_the_models(database_url):
    engine = create_engine(database_url)
    assert set(inspect(engine).get_table_names()) >= EXPECTED_TABLES
    with engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert diff == [], f"models and migrations differ: {diff}"


def test_downgrade_to_base_and_upgrade_again(database_url):
    downgrade(database_url, "base")
    engine = create_engine(database_url)
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    upgrade(database_url)
    assert set(inspect(engine).get_table_names()) >= EXPECTED_TABLES
    engine.dispose()


def test_single_revision_history(database_url):
    from alembic.script import ScriptDirectory

    script = ScriptDirectory.from_config(alembic_config(database_url))
    assert len(script.get_heads()) == 1
    command.check(alembic_config(database_url))
