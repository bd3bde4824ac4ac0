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


ITERATION_STATUSES = ("created", "running", "done", "failed", "cancelled")
REWARD_MODEL_STATUSES = ("created", "training", "ready", "failed")


def _rows_at_0005(connection) -> None:
    """Iterations and reward models in every status, and rows of other tables that point at them
    (SQLite rebuilds both tables for their CHECK constraints: the references must survive)."""
    from sqlalchemy import text

    for offset, status in enumerate(ITERATION_STATUSES):
        connection.execute(
            text(
                'INSERT INTO iteration (id, "index", parent_id, status, phase, config, created_at, updated_at) '
                "VALUES (:id, :id, :parent, :status, 'labeling', '{}', CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
            ),
            {"id": 10 + offset, "parent": 10 + offset - 1 if offset else None, "status": status},
        )
    for offset, status in enumerate(REWARD_MODEL_STATUSES):
        connection.execute(
            text(
                "INSERT INTO reward_model (id, iteration_id, parent_id, status, config, metrics, created_at) "
                "VALUES (:id, :iteration, :parent, :status, '{}', '{}', CURRENT_TIMESTAMP)"
            ),
            {
                "id": 20 + offset,
                "iteration": 10 + offset,
                "parent": 20 + offset - 1 if offset else None,
                "status": status,
            },
        )
    connection.execute(
        text(
            "INSERT INTO job (id, kind, iteration_id, target_id, status, current, attempts, created_at) "
            "VALUES (30, 'rm.train', 11, 21, 'running', 0, 1, CURRENT_TIMESTAMP)"
        )
    )
    connection.execute(
        text(
            "INSERT INTO batch (id, iteration_id, purpose, size, labels_per_pair, created_at) "
            "VALUES (31, 12, 'train', 0, 1, CURRENT_TIMESTAMP)"
        )
    )
    connection.execute(
        text(
            "INSERT INTO policy (id, iteration_id, task, seed, kind, config, created_at) "
            "VALUES (32, 12, 'HandOver', 0, 'original', '{}', CURRENT_TIMESTAMP)"
        )
    )
    connection.execute(
        text(
            'INSERT INTO training_metric (id, reward_model_id, step, "values", created_at) '
            "VALUES (33, 22, 1, '{}', CURRENT_TIMESTAMP)"
        )
    )


def test_upgrading_a_database_of_the_previous_schema_keeps_its_iteration_and_reward_model_statuses(
    database_url,
):
    """A database at 0005 (statuses as free strings) with iterations and reward models in every
    status, and jobs, batches, policies and metrics pointing at them, upgrades to head: every row
    and reference stays, the ORM reads the statuses as the enums, and a status outside them is
    refused by the database from then on."""
    import pytest
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError
    from sqlalchemy.orm import Session

    from server.db.models import Iteration, IterationStatus, RewardModel, RewardModelStatus

    downgrade(database_url, "0005")
    engine = create_engine(database_url)
    with engine.begin() as connection:
        _rows_at_0005(connection)
    engine.dispose()
    upgrade(database_url)
    engine = create_engine(database_url)
    with engine.connect() as connection:
        iterations = connection.execute(text("SELECT id, parent_id, status FROM iteration ORDER BY id")).all()
        reward_models = connection.execute(
            text("SELECT id, iteration_id, parent_id, status FROM reward_model ORDER BY id")
        ).all()
        references = connection.execute(
            text(
                "SELECT (SELECT iteration_id FROM job WHERE id = 30), (SELECT iteration_id FROM batch), "
                "(SELECT iteration_id FROM policy), (SELECT reward_model_id FROM training_metric)"
            )
        ).one()
    assert [tuple(row) for row in iterations] == [
        (10 + i, 10 + i - 1 if i else None, status) for i, status in enumerate(ITERATION_STATUSES)
    ]
    assert [tuple(row) for row in reward_models] == [
        (20 + i, 10 + i, 20 + i - 1 if i else None, status) for i, status in enumerate(REWARD_MODEL_STATUSES)
    ]
    assert tuple(references) == (11, 12, 12, 22)
    with Session(engine) as session:
        assert [row.status for row in session.query(Iteration).order_by(Iteration.id)] == list(
            IterationStatus
        )
        assert [row.status for row in session.query(RewardModel).order_by(RewardModel.id)] == list(
            RewardModelStatus
        )
    for table in ("iteration", "reward_model"):
        with pytest.raises(IntegrityError), engine.begin() as connection:
            connection.execute(text(f"UPDATE {table} SET status = 'paused' WHERE id IN (10, 20)"))
    engine.dispose()


def test_a_status_outside_the_enums_stops_the_upgrade_and_changes_nothing(database_url):
    """At 0005 a status is any string: one that the enums do not know stops the upgrade with the
    table, value and row named, and the database stays at 0005 with its rows as they were."""
    import pytest
    from sqlalchemy import text

    downgrade(database_url, "0005")
    engine = create_engine(database_url)
    with engine.begin() as connection:
        _rows_at_0005(connection)
        connection.execute(text("UPDATE reward_model SET status = 'paused' WHERE id = 21"))
    try:
        with pytest.raises(
            RuntimeError, match=r"reward_model: 1 row\(s\) with status 'paused' \(first id 21\)"
        ):
            upgrade(database_url)
        with engine.connect() as connection:
            assert connection.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0005"
            statuses = connection.execute(text("SELECT status FROM reward_model ORDER BY id")).scalars().all()
        assert statuses == ["created", "paused", "ready", "failed"]
    finally:
        with engine.begin() as connection:
            connection.execute(text("UPDATE reward_model SET status = 'training' WHERE id = 21"))
        engine.dispose()
        upgrade(database_url)  # the next test (one database per session on PostgreSQL) expects head


def test_the_task_finetuned_kind_upgrades_a_0006_database_and_blocks_a_downgrade_that_would_lose_it(
    database_url,
):
    """0007 widens policy.kind's CHECK constraint: a 0006 database's policies, and the checkpoints
    that point at them (SQLite rebuilds the policy table), stay as they were; the new kind is
    accepted and an unknown one still refused; going back to 0006 is refused, naming the count,
    while a task_finetuned policy exists."""
    import pytest
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError

    downgrade(database_url, "0006")
    engine = create_engine(database_url)
    with engine.begin() as connection:
        _rows_at_0005(connection)  # the same rows are valid at 0006
        connection.execute(
            text(
                "INSERT INTO policy (id, iteration_id, task, seed, kind, parent_id, config, created_at) "
                "VALUES (34, 12, 'HandOver', 0, 'rm_finetuned', 32, '{}', CURRENT_TIMESTAMP)"
            )
        )
        connection.execute(
            text(
                "INSERT INTO checkpoint (id, policy_id, step, path, kept, created_at) "
                "VALUES (35, 34, 100, 'p/34/100', true, CURRENT_TIMESTAMP)"
            )
        )
    engine.dispose()
    upgrade(database_url)
    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            policies = connection.execute(text("SELECT id, kind, parent_id FROM policy ORDER BY id")).all()
            owner = connection.execute(text("SELECT policy_id FROM checkpoint WHERE id = 35")).scalar()
        assert [tuple(p) for p in policies] == [
            (32, "original", None),
            (34, "rm_finetuned", 32),
        ] and owner == 34
        with engine.begin() as connection:
            connection.execute(text("UPDATE policy SET kind = 'task_finetuned' WHERE id = 34"))
        with pytest.raises(IntegrityError), engine.begin() as connection:
            connection.execute(text("UPDATE policy SET kind = 'scripted' WHERE id = 34"))
        engine.dispose()
        with pytest.raises(RuntimeError, match=r"1 policy row\(s\) of kind 'task_finetuned'"):
            downgrade(database_url, "0006")
        with engine.connect() as connection:
            assert connection.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0007"
    finally:
        with engine.begin() as connection:
            connection.execute(text("DELETE FROM checkpoint WHERE id = 35"))
            connection.execute(text("DELETE FROM policy WHERE id = 34"))
        engine.dispose()
    downgrade(database_url, "0006")
    upgrade(database_url)  # the next test (one database per session on PostgreSQL) expects head
