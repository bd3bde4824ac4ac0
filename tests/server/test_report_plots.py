"""The dashboard's plot functions and its numbers (labeler throughput, learning curves, the
iteration list's summaries), over rows that tests/server/dashboard_rows.py writes directly."""

from __future__ import annotations

from datetime import timedelta

import pytest

from server.db.base import utcnow
from server.db.models import Batch, BatchPurpose, Iteration, Pair, PolicyKind, Role
from server.services import dashboard, plots
from server.services.users import create_user
from tests.server.dashboard_rows import (
    PNG_SIGNATURE,
    TASKS,
    add_pair,
    add_policy_with_rollouts,
    build_evaluated_iteration,
    label_pair,
    png_size,
)

# ---- the plot functions ------------------------------------------------------------------------


def _curve(policy_id=1, task="HandOver", kind="original", n=5, **kw) -> plots.Curve:
    values = {
        "task_reward": [0.1 * i for i in range(n)],
        "success_rate": [None] + [i / n for i in range(1, n)],
    }
    if kind == "rm_finetuned":
        values["r_hf"] = [0.05 * i for i in range(n)]
    return plots.Curve(policy_id, task, kind, list(range(1, n + 1)), values, **kw)


def test_learning_curves_are_a_png_with_one_column_per_task():
    one = plots.learning_curves_png([_curve()])
    three = plots.learning_curves_png(
        [_curve(), _curve(2, "DoorOpen"), _curve(3, kind="rm_finetuned", offset=5)],
        ["HandOver", "DoorOpen", "PenSpin"],  # a task without metrics still gets its column
    )
    for data in (one, three):
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5_000
    assert png_size(three)[0] > png_size(one)[0] * 1.5
    assert png_size(one)[1] > 600  # three rows


def test_learning_curves_refuse_empty_data_and_survive_missing_values():
    with pytest.raises(plots.NoData, match="no training metrics"):
        plots.learning_curves_png([])
    with pytest.raises(plots.NoData):
        plots.learning_curves_png([plots.Curve(1, "HandOver", "original", [], {})])
    # Steps without any value of a row (success before the first episode, r_HF of originals,
    # NaN from the worker): the axes say so instead of failing.
    gaps = plots.Curve(1, "HandOver", "original", [1, 2], {"task_reward": [float("nan"), None]})
    assert plots.learning_curves_png([gaps]).startswith(PNG_SIGNATURE)


def test_consistency_plot_needs_points_with_both_scores():
    points = [
        plots.ConsistencyPoint(1, "HandOver", "original", -0.5, 0.1),
        plots.ConsistencyPoint(2, "HandOver", "rm_finetuned", 0.5, 0.4),
        plots.ConsistencyPoint(3, "DoorOpen", "rm_finetuned", 0.2, 0.3),
        plots.ConsistencyPoint(4, "DoorOpen", "original", None, 0.3),
    ]
    data = plots.consistency_png(points)
    assert data.startswith(PNG_SIGNATURE) and len(data) > 5_000
    assert plots.consistency_png(points[:1]).startswith(PNG_SIGNATURE)  # one point: r undefined
    with pytest.raises(plots.NoData, match="not been analysed"):
        plots.consistency_png([])
    with pytest.raises(plots.NoData):
        plots.consistency_png([plots.ConsistencyPoint(1, "HandOver", "original", 0.5, None)])


def test_pearson():
    assert plots.pearson([1, 2, 3], [2, 4, 6]) == pytest.approx(1.0)
    assert plots.pearson([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert plots.pearson([1, 2, 3, 4], [1, 3, 2, 4]) == pytest.approx(0.8)
    assert plots.pearson([1, 2], [1, 2]) is None
    assert plots.pearson([1, 2, 3], [5, 5, 5]) is None


# ---- service numbers ---------------------------------------------------------------------------


def test_throughput_against_hand_counted_labels(db, store):
    now = utcnow()
    built = build_evaluated_iteration(db, store, now=now)
    with db.session() as session:
        ana, bo = built.labeler_ids
        other = Iteration(index=9, status="running", phase="labeling", config={})
        session.add(other)
        session.flush()
        elsewhere = Batch(iteration_id=other.id, purpose=BatchPurpose.train, size=1, labels_per_pair=5)
        session.add(elsewhere)
        session.flush()
        pair = session.get(Pair, built.train_pair_ids[0])
        foreign = add_pair(
            session, elsewhere, "HandOver", pair.trajectory_a_id, pair.trajectory_b_id, wanted=5
        )
        label_pair(session, foreign, ana, None, now)  # another iteration's batch: not counted
        second = session.get(Pair, built.train_pair_ids[1])
        # not in the last hour
        label_pair(session, second, ana, second.trajectory_a_id, now - timedelta(hours=3))
        session.commit()
        result = dashboard.throughput(session, built.iteration_id, now=now)
    rows = {row.labeler_id: row for row in result.labelers}
    # From build_evaluated_iteration: eval labels at now - (30 - 5k - seed) min, labeler (seed + k) % 2:
    # ana: seed 0 k 0 (30 min) and seed 1 k 1 (24 min) per task, so 30, 30, 24, 24 and the train label
    # at 20 min; bo: 29, 29, 25, 25 and the train label at 19 min. Plus ana's label 3 h ago.
    assert (rows[ana].labels, rows[ana].last_hour) == (6, 5)
    assert (rows[bo].labels, rows[bo].last_hour) == (5, 5)
    assert (result.labels, result.last_hour, result.window_minutes) == (11, 10, 60)
    # ana's gaps: 2 h 30 min (a break), 0, 6, 0, 4 min: 4 labels in 10 minutes of labeling = 24 / h.
    assert rows[ana].per_hour == pytest.approx(24.0)
    # bo's: 0, 4, 0, 6 min: 4 in 10 minutes.
    assert rows[bo].per_hour == pytest.approx(24.0)
    assert rows[ana].last_label_at == now - timedelta(minutes=20)


def test_throughput_per_hour_needs_two_labels(db):
    with db.session() as session:
        user = create_user(session, "solo", "password-123", Role.labeler)
        iteration = Iteration(index=1, status="running", phase="labeling", config={})
        session.add(iteration)
        session.flush()
        policy, trajectories = add_policy_with_rollouts(
            session, iteration, "HandOver", 0, PolicyKind.original, 0.5
        )
        batch = Batch(iteration_id=iteration.id, purpose=BatchPurpose.train, size=1, labels_per_pair=1)
        session.add(batch)
        session.flush()
        label_pair(
            session, add_pair(session, batch, "HandOver", *trajectories), user.id, trajectories[0], utcnow()
        )
        session.commit()
        result = dashboard.throughput(session, iteration.id)
    assert [(r.username, r.labels, r.last_hour, r.per_hour) for r in result.labelers] == [
        ("solo", 1, 1, None)
    ]


def test_fine_tuning_curves_continue_after_their_parents(db, built):
    with db.session() as session:
        tasks, curves = dashboard.learning_curves(session, built.iteration_id)
    assert tasks == list(TASKS)
    by_id = {c.policy_id: c for c in curves}
    assert sorted(by_id) == sorted(built.originals + built.finetuned)
    for child_id, parent_id in zip(built.finetuned, built.originals, strict=True):
        child, parent = by_id[child_id], by_id[parent_id]
        assert parent.earlier and parent.offset == 0 and list(parent.steps) == [1, 2, 3, 4, 5]
        assert not child.earlier and child.offset == 5 and list(child.steps) == [1, 2, 3]
        assert child.values["r_hf"][0] is not None and parent.values["r_hf"] == [None] * 5


def test_list_summaries(db, built):
    with db.session() as session:
        iterations = [session.get(Iteration, i) for i in (built.parent_id, built.iteration_id)]
        fresh = Iteration(index=3, status="created", config={"pairs_per_batch": 5, "labels_per_pair": 2})
        session.add(fresh)
        session.flush()
        out = dashboard.summaries(session, [*iterations, fresh])
    first, second, third = out[built.parent_id], out[built.iteration_id], out[fresh.id]
    assert (first.train.labels_in, first.train.wanted, first.eval, first.val_accuracy) == (1, 1, None, 0.75)
    assert (second.train.labels_in, second.train.wanted) == (2, 4)
    assert (second.eval.labels_in, second.eval.wanted, second.val_accuracy) == (8, 8, None)
    assert (third.train.labels_in, third.train.wanted, third.eval) == (0, 10, None)
