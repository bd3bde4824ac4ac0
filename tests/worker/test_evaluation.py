"""The analysis of an evaluated iteration (worker/evaluation.py) with a tiny trained RM artifact."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Iteration, Job, JobStatus, RewardModel, Trajectory
from server.services.evaluation import evaluate
from server.services.reports import iteration_report
from tests.server.loop_rows import build_loop, pairs_of
from worker.evaluation import evaluate_iteration, tsne_path
from worker.reports.diversity import load_joint_pos, mean_pairwise_distance
from worker.training.rm.export import load_reward_model, train_and_save
from worker.training.rm.model import step_rewards
from worker.training.rm.synthetic import jerk_labels
from worker.training.rm.trainer import RMTrainConfig

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)


def _train_rm(store: ArtifactStore, relative: str, seed: int) -> None:
    """A tiny RM trained on synthetic jerk labels, saved the way the rm.train job saves it."""
    labels = jerk_labels(np.random.default_rng(seed), 12, lengths=(20, 30))
    config = RMTrainConfig(batch_size=32, max_steps=6, eval_every=3, val_fraction=0.3, seed=seed)
    train_and_save(labels, store.path(relative), config)


@pytest.fixture
def evaluated(db, settings, monkeypatch):
    monkeypatch.setattr("server.jobs.send_now", lambda *args: None)
    loop = build_loop(db, settings)
    store = ArtifactStore(settings.artifacts_dir)
    _train_rm(store, "reward_models/1", seed=1)
    _train_rm(store, "reward_models/2", seed=2)
    with db.session() as session:
        accepted = evaluate(session, settings, loop.it2)
    return loop, store, accepted


def _results(db, iteration_id):
    with db.session() as session:
        return session.get(Iteration, iteration_id).results["evaluation"]


def test_scores_are_the_mean_per_step_reward_and_the_tsne_png_exists(db, settings, evaluated):
    loop, store, accepted = evaluated
    steps: list[tuple[int, int]] = []
    out = evaluate_iteration(db, store, loop.it2, progress=lambda i, n: steps.append((i, n)))
    assert out == _results(db, loop.it2)
    assert out["reward_model_id"] == loop.rm2  # its own RM is ready
    assert steps[-1][0] == steps[-1][1]

    selected = {t for ids in loop.rollouts.values() for t in ids}
    shown = {t for _, a, b in pairs_of(db, accepted.batch_id) + pairs_of(db, loop.train2) for t in (a, b)}
    assert {int(t) for t in out["trajectory_scores"]} == selected | shown
    assert not {loop.stale[p] for p in loop.stale} & {int(t) for t in out["trajectory_scores"]}

    model = load_reward_model(store.path("reward_models/2"))
    with db.session() as session:
        paths = {t.id: t.npz_path for t in session.scalars(select(Trajectory))}
    for tid in list(selected)[:5]:
        with np.load(store.path(paths[tid])) as arrays:
            direct = float(step_rewards(model, arrays["joint_pos"], arrays["actions"]).mean())
        assert out["trajectory_scores"][str(tid)] == pytest.approx(direct, abs=1e-6)
    for pid, ids in loop.rollouts.items():
        assert out["policy_scores"][str(pid)] == pytest.approx(
            np.mean([out["trajectory_scores"][str(t)] for t in ids]), abs=1e-9
        )

    rows = {(row["task"], row["kind"]): row for row in out["diversity"]}
    assert set(rows) == {(t, k) for t in ("HandOver", "CatchUnderarm") for k in ("original", "rm_finetuned")}
    for (task, kind), row in rows.items():
        policies = loop.originals if kind == "original" else loop.finetuned
        ids = [policies[(task, s)] for s in (0, 1)]
        trajectories = [t for pid in ids for t in loop.rollouts[pid]]
        owners = [pid for pid in ids for _ in loop.rollouts[pid]]
        mean, _ = mean_pairwise_distance(load_joint_pos([store.path(paths[t]) for t in trajectories]), owners)
        assert row["mean_pairwise_distance"] == pytest.approx(mean)
        assert (row["policies"], row["trajectories"]) == (2, 6)
        expected = f"reports/iteration-{loop.it2}/tsne-{task}.png"
        assert row["tsne_path"] == tsne_path(loop.it2, task) == expected
        assert store.path(row["tsne_path"]).read_bytes()[:8] == PNG

    again = evaluate_iteration(db, store, loop.it2)  # idempotent: the same content again
    assert {k: v for k, v in again.items() if k != "finished_at"} == {
        k: v for k, v in out.items() if k != "finished_at"
    }

    # the report now has the RM's score beside every c_HF
    with db.session() as session:
        report = iteration_report(session, loop.it2)
    assert report.evaluation is not None and report.evaluation.analysed
    scores = out["policy_scores"]
    assert all(row.rm_score == pytest.approx(scores[str(row.policy_id)]) for row in report.consistency)
    assert all(row.rm_score is not None for row in report.consistency_sets)
    assert len(report.diversity) == 4


def test_without_its_own_rm_the_parents_rm_scores(db, settings, evaluated):
    loop, store, _ = evaluated
    with db.session() as session:
        session.get(RewardModel, loop.rm2).status = "training"
        session.commit()
    out = evaluate_iteration(db, store, loop.it2)
    assert out["reward_model_id"] == loop.rm1
    with db.session() as session:
        session.get(RewardModel, loop.rm1).status = "failed"
        session.commit()
    with pytest.raises(ValueError, match="no ready reward model"):
        evaluate_iteration(db, store, loop.it2)


def test_the_celery_task_runs_as_its_job_row(db, evaluated, settings_env):
    loop, _, accepted = evaluated
    from worker.orchestrator import RESENDABLE
    from worker.tasks.evaluation import evaluate as task

    assert task.name in RESENDABLE
    result = task(loop.it2, accepted.job_id)
    assert result["reward_model_id"] == loop.rm2 and result["trajectories"] > 0
    with db.session() as session:
        job = session.get(Job, accepted.job_id)
        assert job.status == JobStatus.succeeded and job.attempts == 1 and job.current == job.total
    assert _results(db, loop.it2)["trajectory_scores"]
