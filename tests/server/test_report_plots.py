"""Dashboard plots and pages: the plot functions, labeler throughput, the plot routes and the
iteration page, over rows built directly (no worker).

``build_evaluated_iteration`` is also the browser test's data (tests/browser/test_admin_iteration_page.py).
"""

from __future__ import annotations

import struct
import uuid
from dataclasses import dataclass, field
from datetime import timedelta

import pytest

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import (
    Batch,
    BatchPurpose,
    Checkpoint,
    Choice,
    Iteration,
    Job,
    JobStatus,
    Label,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    Role,
    TrainingMetric,
    Trajectory,
    VideoStatus,
)
from server.services import dashboard, plots
from server.services.users import create_user

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TASKS = ("HandOver", "DoorOpen")
# Eval answers per task, one label per (fine-tuned, original) pair: "f" prefers the fine-tuned
# trajectory, "o" the original, "n" Not Sure. Hand-counted shares are in the tests.
EVAL_ANSWERS = {"HandOver": "ffof", "DoorOpen": "foon"}
SUCCESS = {  # task -> (original seeds, fine-tuned seeds)
    "HandOver": ((0.4, 0.6), (0.7, 0.9)),
    "DoorOpen": ((0.2, 0.4), (0.3, 0.5)),
}


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_SIGNATURE
    return struct.unpack(">II", data[16:24])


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


# ---- rows --------------------------------------------------------------------------------------


@dataclass
class Built:
    parent_id: int
    iteration_id: int
    labeler_ids: list[int]
    eval_batch_id: int = 0
    train_pair_ids: list[int] = field(default_factory=list)
    originals: list[int] = field(default_factory=list)
    finetuned: list[int] = field(default_factory=list)


def _label(session, pair: Pair, labeler_id: int, preferred: int | None, at) -> None:
    session.add(
        Label(
            pair_id=pair.id,
            labeler_id=labeler_id,
            choice=Choice.not_sure
            if preferred is None
            else Choice.left
            if preferred == pair.trajectory_a_id
            else Choice.right,
            left_trajectory_id=pair.trajectory_a_id,
            preferred_trajectory_id=preferred,
            watch_ms=4000,
            client_token=uuid.uuid4().hex,
            created_at=at,
        )
    )
    pair.labels_missing -= 1


def _pair(session, batch: Batch, task: str, a: int, b: int, wanted: int = 1) -> Pair:
    pair = Pair(
        batch_id=batch.id,
        task=task,
        trajectory_a_id=a,
        trajectory_b_id=b,
        labels_wanted=wanted,
        labels_missing=wanted,
    )
    session.add(pair)
    session.flush()
    return pair


def _policy_with_rollouts(session, iteration, task, seed, kind, success, parent=None, rm_id=None, steps=5):
    policy = Policy(
        iteration_id=iteration.id,
        task=task,
        seed=seed,
        kind=kind,
        parent_id=parent,
        config={"reward_model_id": rm_id} if rm_id else {},
    )
    session.add(policy)
    session.flush()
    checkpoint = Checkpoint(
        policy_id=policy.id, step=steps, path=f"runs/{policy.id}/ckpt", success_rate=success, kept=True
    )
    session.add(checkpoint)
    session.flush()
    trajectories = [
        Trajectory(
            task=task, policy_id=policy.id, checkpoint_id=checkpoint.id, seed=k, length=40, n_hands=2,
            npz_path=f"trajectories/{policy.id}-{k}.npz", video_path=f"videos/{policy.id}-{k}.mp4",
            video_status=VideoStatus.ready,
        )
        for k in range(2)
    ]  # fmt: skip
    session.add_all(trajectories)
    for step in range(1, steps + 1):
        values = {"task_reward": 0.1 * step + 0.02 * seed, "success_rate": min(1.0, success * step / steps)}
        if kind == PolicyKind.rm_finetuned:
            values["r_hf"] = 0.2 + 0.05 * step - 0.01 * seed
        session.add(TrainingMetric(policy_id=policy.id, step=step, values=values))
    session.flush()
    return policy, [t.id for t in trajectories]


def write_tsne_png(store: ArtifactStore, relative: str, policy_labels: list[str]) -> None:
    """A t-SNE-like PNG drawn by the worker's own plot function: a cluster of points per policy."""
    import numpy as np

    from worker.reports.diversity import plot_tsne

    rng = np.random.default_rng(0)
    centres = rng.normal(0, 8, (len(policy_labels), 2))
    embedding = np.concatenate([c + rng.normal(0, 1.5, (60, 2)) for c in centres])
    labels = [label for label in policy_labels for _ in range(60)]
    plot_tsne(embedding, labels, store.path(relative), title="t-SNE of HandOver joint positions")


def build_evaluated_iteration(db, store: ArtifactStore, now=None) -> Built:
    """Iteration 1 (done: originals, a labelled train batch of HandOver only, a ready RM) and
    iteration 2 (running, labeling: fine-tuned children, 2 of 4 train labels in, an eval batch
    with the labels of ``EVAL_ANSWERS``, an analysed evaluation with diversity and a t-SNE PNG)."""
    now = now or utcnow()
    with db.session() as session:
        labelers = [
            create_user(session, f"{name}-{uuid.uuid4().hex[:4]}", "password-123", Role.labeler)
            for name in ("ana", "bo")
        ]
        labeler_ids = [u.id for u in labelers]
        config1 = {
            "tasks": list(TASKS),
            "seeds_per_task": 2,
            "rollouts_per_checkpoint": 2,
            "pairs_per_batch": 1,
            "labels_per_pair": 1,
        }
        first = Iteration(index=1, status="done", phase="done", config=config1)
        session.add(first)
        session.flush()
        originals: dict[tuple[str, int], tuple[Policy, list[int]]] = {}
        for task in TASKS:
            for seed in range(2):
                originals[(task, seed)] = _policy_with_rollouts(
                    session, first, task, seed, PolicyKind.original, SUCCESS[task][0][seed]
                )
        train1 = Batch(iteration_id=first.id, purpose=BatchPurpose.train, size=1, labels_per_pair=1)
        session.add(train1)
        session.flush()
        a, b = originals[("HandOver", 0)][1][0], originals[("HandOver", 1)][1][0]
        _label(session, _pair(session, train1, "HandOver", a, b), labeler_ids[0], a, now - timedelta(days=1))
        rm = RewardModel(
            iteration_id=first.id, status="ready", path="reward_models/1",
            metrics={"val_pair_accuracy": 0.75, "val_window_accuracy": 0.7, "val_loss": 0.52, "data": {"labels": 1, "pairs": 1, "windows": 33}},
        )  # fmt: skip
        session.add(rm)
        session.flush()

        config2 = config1 | {"pairs_per_batch": 2, "labels_per_pair": 2}
        second = Iteration(index=2, parent_id=first.id, status="running", phase="labeling", config=config2)
        session.add(second)
        session.flush()
        built = Built(parent_id=first.id, iteration_id=second.id, labeler_ids=labeler_ids)
        eval_batch = Batch(iteration_id=second.id, purpose=BatchPurpose.eval, size=8, labels_per_pair=1)
        train2 = Batch(iteration_id=second.id, purpose=BatchPurpose.train, size=2, labels_per_pair=2)
        session.add_all([eval_batch, train2])
        session.flush()
        built.eval_batch_id = eval_batch.id
        children: dict[tuple[str, int], tuple[Policy, list[int]]] = {}
        for task in TASKS:
            answers = iter(EVAL_ANSWERS[task])
            for seed in range(2):
                parent, theirs = originals[(task, seed)]
                child, mine = _policy_with_rollouts(
                    session, second, task, seed, PolicyKind.rm_finetuned, SUCCESS[task][1][seed],
                    parent=parent.id, rm_id=rm.id, steps=3,
                )  # fmt: skip
                children[(task, seed)] = (child, mine)
                built.originals.append(parent.id)
                built.finetuned.append(child.id)
                for k in range(2):
                    pair = _pair(session, eval_batch, task, mine[k], theirs[k])
                    answer = next(answers)
                    preferred = {"f": mine[k], "o": theirs[k], "n": None}[answer]
                    _label(
                        session,
                        pair,
                        labeler_ids[(seed + k) % 2],
                        preferred,
                        now - timedelta(minutes=30 - 5 * k - seed),
                    )
        hand = [children[("HandOver", s)][1] for s in range(2)]
        pairs = [_pair(session, train2, "HandOver", hand[0][k], hand[1][k], wanted=2) for k in range(2)]
        built.train_pair_ids = [p.id for p in pairs]
        _label(session, pairs[0], labeler_ids[0], hand[0][0], now - timedelta(minutes=20))
        _label(session, pairs[0], labeler_ids[1], hand[1][0], now - timedelta(minutes=19))

        ok = JobStatus.succeeded
        for policy, _ in children.values():
            session.add(
                Job(
                    kind="ppo.train_policy",
                    target_id=policy.id,
                    iteration_id=second.id,
                    status=ok,
                    attempts=1,
                )
            )
            session.add(
                Job(
                    kind="sim.collect_trajectories",
                    target_id=policy.id,
                    iteration_id=second.id,
                    status=ok,
                    attempts=1,
                )
            )
        for _, mine in children.values():
            for trajectory_id in mine:
                session.add(
                    Job(
                        kind="sim.render_trajectory",
                        target_id=trajectory_id,
                        iteration_id=second.id,
                        status=ok,
                        attempts=1,
                    )
                )
        session.add(
            Job(kind="iteration.evaluate", target_id=second.id, iteration_id=second.id, status=ok, attempts=2,
                message="scored 16 trajectories")
        )  # fmt: skip

        for policy, theirs in originals.values():
            session.add(
                Job(
                    kind="ppo.train_policy", target_id=policy.id, iteration_id=first.id, status=ok, attempts=1
                )
            )
            session.add(
                Job(
                    kind="sim.collect_trajectories",
                    target_id=policy.id,
                    iteration_id=first.id,
                    status=ok,
                    attempts=1,
                )
            )
            for trajectory_id in theirs:
                session.add(
                    Job(
                        kind="sim.render_trajectory",
                        target_id=trajectory_id,
                        iteration_id=first.id,
                        status=ok,
                        attempts=1,
                    )
                )
        session.add(Job(kind="rm.train", target_id=rm.id, iteration_id=first.id, status=ok, attempts=1))

        tsne_path = f"reports/iteration-{second.id}/tsne-HandOver.png"
        hand_policies = [
            f"{p.kind.value} seed {p.seed} (#{p.id})"
            for p, _ in (
                *(originals[("HandOver", s)] for s in range(2)),
                *(children[("HandOver", s)] for s in range(2)),
            )
        ]
        write_tsne_png(store, tsne_path, hand_policies)
        scores = {str(p.id): 0.1 + 0.02 * i for i, (p, _) in enumerate(originals.values())}
        scores |= {str(p.id): 0.4 + 0.03 * i for i, (p, _) in enumerate(children.values())}
        second.results = {
            "evaluation": {
                "reward_model_id": rm.id,
                "finished_at": now.isoformat(),
                "policy_scores": scores,
                "diversity": [
                    {"task": "HandOver", "kind": "original", "mean_pairwise_distance": 3.25, "policies": 2, "trajectories": 4, "tsne_path": tsne_path},
                    {"task": "HandOver", "kind": "rm_finetuned", "mean_pairwise_distance": 2.5, "policies": 2, "trajectories": 4, "tsne_path": tsne_path},
                    {"task": "DoorOpen", "kind": "original", "mean_pairwise_distance": 4.0, "policies": 2, "trajectories": 4, "tsne_path": None},
                ],
            }
        }  # fmt: skip
        session.commit()
    return built


@pytest.fixture
def store(app) -> ArtifactStore:
    return app.state.store


@pytest.fixture
def built(db, store) -> Built:
    return build_evaluated_iteration(db, store)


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
        foreign = _pair(session, elsewhere, "HandOver", pair.trajectory_a_id, pair.trajectory_b_id, wanted=5)
        _label(session, foreign, ana, None, now)  # another iteration's batch: not counted
        second = session.get(Pair, built.train_pair_ids[1])
        _label(session, second, ana, second.trajectory_a_id, now - timedelta(hours=3))  # not in the last hour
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
        policy, trajectories = _policy_with_rollouts(
            session, iteration, "HandOver", 0, PolicyKind.original, 0.5
        )
        batch = Batch(iteration_id=iteration.id, purpose=BatchPurpose.train, size=1, labels_per_pair=1)
        session.add(batch)
        session.flush()
        _label(session, _pair(session, batch, "HandOver", *trajectories), user.id, trajectories[0], utcnow())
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


# ---- routes ------------------------------------------------------------------------------------

PLOTS = ("learning_curves.png", "consistency.png", "tsne/HandOver.png")


def test_plot_routes_are_for_admins(client, make_user, built):
    labeler = make_user("labeler")
    for name in PLOTS:
        url = f"/api/v1/reports/{built.iteration_id}/plots/{name}"
        assert client.get(url).status_code == 401, name
        assert client.get(url, headers=labeler.headers).status_code == 403, name
    assert client.get(f"/api/v1/reports/{built.iteration_id}/throughput").status_code == 401


def test_plot_routes_404_for_an_unknown_iteration(client, admin):
    for url in [f"/api/v1/reports/999/plots/{name}" for name in PLOTS] + ["/api/v1/reports/999/throughput"]:
        response = client.get(url, headers=admin.headers)
        assert response.status_code == 404, url
        assert "iteration 999 does not exist" in response.json()["detail"]


def test_plots_are_pngs_with_an_etag(client, admin, built):
    for name in PLOTS:
        url = f"/api/v1/reports/{built.iteration_id}/plots/{name}"
        response = client.get(url, headers=admin.headers)
        assert response.status_code == 200, (name, response.text)
        assert response.headers["content-type"] == "image/png"
        assert response.content.startswith(PNG_SIGNATURE) and len(response.content) > 1_000
        assert "no-cache" in response.headers["cache-control"]
        again = client.get(url, headers=admin.headers | {"If-None-Match": response.headers["etag"]})
        assert again.status_code == 304 and again.content == b"", name
    curves = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png", headers=admin.headers
    )
    assert png_size(curves.content)[0] > 700  # two task columns


def test_the_learning_curves_etag_changes_with_a_new_metrics_row(client, admin, db, built):
    url = f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png"
    etag = client.get(url, headers=admin.headers).headers["etag"]
    with db.session() as session:
        session.add(
            TrainingMetric(policy_id=built.finetuned[0], step=4, values={"task_reward": 0.9, "r_hf": 0.5})
        )
        session.commit()
    response = client.get(url, headers=admin.headers | {"If-None-Match": etag})
    assert response.status_code == 200 and response.headers["etag"] != etag


def test_plots_without_data_are_404_with_the_reason(client, admin, db, store):
    with db.session() as session:
        iteration = Iteration(
            index=1, status="running", phase="training_policies", config={"tasks": ["HandOver"]}
        )
        session.add(iteration)
        session.flush()
        session.add(Policy(iteration_id=iteration.id, task="HandOver", seed=0))
        session.commit()
        iteration_id = iteration.id
    base = f"/api/v1/reports/{iteration_id}/plots"
    response = client.get(f"{base}/learning_curves.png", headers=admin.headers)
    assert response.status_code == 404 and "no training metrics yet" in response.json()["detail"]
    response = client.get(f"{base}/consistency.png", headers=admin.headers)
    assert response.status_code == 404 and "not been analysed" in response.json()["detail"]
    response = client.get(f"{base}/tsne/HandOver.png", headers=admin.headers)
    assert response.status_code == 404 and "no t-SNE plot of HandOver" in response.json()["detail"]


def test_a_tsne_path_whose_file_is_gone_is_404(client, admin, built, store):
    store.path(f"reports/iteration-{built.iteration_id}/tsne-HandOver.png").unlink()
    response = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/tsne/HandOver.png", headers=admin.headers
    )
    assert response.status_code == 404
    response = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/tsne/DoorOpen.png", headers=admin.headers
    )
    assert response.status_code == 404  # its row has no path


def test_throughput_route(client, admin, built):
    body = client.get(f"/api/v1/reports/{built.iteration_id}/throughput", headers=admin.headers).json()
    assert (body["labels"], body["last_hour"]) == (10, 10)
    assert sorted(row["labels"] for row in body["labelers"]) == [5, 5]


# ---- pages -------------------------------------------------------------------------------------


def _login(client, account) -> None:
    response = client.post("/login", data={"username": account.username, "password": account.password})
    assert response.status_code in (200, 303), response.text


def test_the_iteration_page_is_gated_like_admin(client, make_user, built):
    url = f"/admin/iterations/{built.iteration_id}"
    response = client.get(url, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == f"/login?next={url}"
    _login(client, make_user("labeler"))
    assert client.get(url).status_code == 403
    client.post("/logout")
    _login(client, make_user("admin"))
    missing = client.get("/admin/iterations/999")
    assert missing.status_code == 404 and "iteration 999 does not exist" in missing.text


def test_the_iteration_page_renders_the_report(client, make_user, built):
    _login(client, make_user("admin"))
    page = client.get(f"/admin/iterations/{built.iteration_id}")
    assert page.status_code == 200
    text = page.text
    main = text.split("<main")[1].split("</main>")[0]
    assert "http://" not in main and "https://" not in main  # nothing from a CDN
    assert "/static/js/admin_iteration.js" in text
    assert text.count("<progress") == 5 + 2  # the phases, train and eval labels
    assert 'aria-label="labeling: 2 of 4"' in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png?v=" in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/consistency.png?v=" in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/tsne/HandOver.png?v=" in text
    assert "/plots/tsne/DoorOpen.png" not in text
    assert "75.0 %" in text  # RM validation accuracy and HandOver's Policy+RM share
    assert "80.0 ± 10.0 %" in text  # HandOver fine-tuned success
    assert client.get("/static/js/admin_iteration.js").status_code == 200


def test_an_iteration_without_data_renders_honest_placeholders(client, make_user, db):
    with db.session() as session:
        iteration = Iteration(index=1, status="created", config={"tasks": ["HandOver"], "pairs_per_batch": 3})
        session.add(iteration)
        session.commit()
        iteration_id = iteration.id
    _login(client, make_user("admin"))
    text = client.get(f"/admin/iterations/{iteration_id}").text
    assert "No training metrics yet" in text and "Not analysed yet" in text
    assert "No reward model yet" in text and "no eval batch yet" in text
    assert "<img" not in text


def test_the_list_links_iterations_and_shows_labels_and_accuracy(client, make_user, built):
    _login(client, make_user("admin"))
    text = client.get("/admin").text
    assert f'href="/admin/iterations/{built.iteration_id}"' in text
    assert f'href="/admin/iterations/{built.parent_id}"' in text
    assert "2 / 4" in text and "8 / 8" in text  # train and eval labels of iteration 2
    assert "75.0 %" in text  # iteration 1's RM


def test_a_second_client_gets_the_png_without_a_second_rendering(client, admin, built, monkeypatch):
    calls = []
    real = plots.learning_curves_png
    monkeypatch.setattr(plots, "learning_curves_png", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    url = f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png"
    first, second = (client.get(url, headers=admin.headers) for _ in range(2))
    assert first.status_code == second.status_code == 200
    assert first.content == second.content and len(calls) == 1


def test_the_iteration_page_says_how_the_train_pairs_are_chosen(client, make_user, db):
    config = {"tasks": ["HandOver"], "pairs_per_batch": 3}
    with db.session() as session:
        first = Iteration(index=1, status="done", config=config | {"pair_selection": "disagreement"})
        session.add(first)
        session.flush()
        second = Iteration(
            index=2, parent_id=first.id, status="created",
            config=config | {"pair_selection": "disagreement", "uniform_share": 0.3},
        )  # fmt: skip
        uniform = Iteration(index=3, status="created", config=config)
        session.add_all([second, uniform])
        session.commit()
        ids = first.id, second.id, uniform.id
    _login(client, make_user("admin"))

    def shown(iteration_id: int) -> str:
        text = client.get(f"/admin/iterations/{iteration_id}").text
        cell = text.split('data-field="pair_selection">')[1].split("</dd>")[0]
        return " ".join(cell.replace('<span class="muted">', "").replace("</span>", "").split())

    assert shown(ids[0]) == "uniform (disagreement asked for; it needs the parent's reward model)"
    assert shown(ids[1]) == (
        f"disagreement by iteration {ids[0]}'s reward model, 30 % of each task's pairs drawn uniformly"
    )
    assert shown(ids[2]) == "uniform"
