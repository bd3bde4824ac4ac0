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


def test_upgrading_a_database_of_the_previous_schema_keeps_its_batches_and_pairs(database_url):
    """A database at 0004 (before pair selection) with a batch and a pair upgrades to head: the rows
    stay, the batch reads as drawn uniformly and the pair has no selection score."""
    from sqlalchemy import text

    downgrade(database_url, "0004")
    engine = create_engine(database_url)
    with engine.begin() as connection:
        for seed in (1, 2):
            connection.execute(
                text(
                    "INSERT INTO trajectory (id, task, seed, length, n_hands, npz_path, video_status, created_at) "
                    "VALUES (:id, 'HandOver', :id, 10, 2, 'x.npz', 'pending', CURRENT_TIMESTAMP)"
                ),
                {"id": seed},
            )
        connection.execute(
            text(
                "INSERT INTO batch (id, purpose, size, labels_per_pair, created_at) "
                "VALUES (7, 'train', 1, 2, CURRENT_TIMESTAMP)"
            )
        )
        connection.execute(
            text(
                "INSERT INTO pair (id, batch_id, task, trajectory_a_id, trajectory_b_id, labels_wanted, "
                "labels_missing, created_at) VALUES (9, 7, 'HandOver', 1, 2, 2, 1, CURRENT_TIMESTAMP)"
            )
        )
    upgrade(database_url)
    with engine.connect() as connection:
        batch = connection.execute(text("SELECT id, size, pair_selection, uniform_share FROM batch")).one()
        pair = connection.execute(
            text("SELECT id, labels_missing, selection_score, selected_uniformly FROM pair")
        ).one()
    engine.dispose()
    assert tuple(batch) == (7, 1, "uniform", None)
    assert tuple(pair) == (9, 1, None, None)
