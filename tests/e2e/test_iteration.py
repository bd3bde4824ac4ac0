"""One tiny iteration end to end: the API launches it, a real Celery worker process (embedded
SQLite broker, beat inside the worker) trains, rolls out and renders, a labeler answers through
the HTTP API, the RM trains, and the next iteration starts fine-tuning with it. Its two tasks are
HandOver and DoorOpenInward, so a task of the later suite goes through every phase too."""

from __future__ import annotations

import os
import signal
import time
import uuid
from datetime import datetime

import pytest
from fastapi.testclient import TestClient

from dexprefs import services
from tests.conftest import BROKER_URL, ROOT, settings_variables

TINY_PPO = {
    "num_envs": 8,
    "total_iterations": 2,
    "checkpoint_every": 2,
    "eval_episodes": 2,
    "keep_success_threshold": 0.0,
    "actor_hidden": [32, 32],
    "critic_hidden": [32, 32],
    "variant": "diversity",
}
BODY = {
    "tasks": ["HandOver", "DoorOpenInward"],  # a catch task and an articulated table task
    "seeds_per_task": 2,
    "ppo": TINY_PPO,
    "rollouts_per_checkpoint": 2,
    "pairs_per_batch": 4,
    "labels_per_pair": 1,
    "rm": {"max_steps": 40, "batch_size": 256, "eval_every": 20},
    "finetune": {"alpha": 0.2},
}


def _tail(logs) -> str:
    """The end of the worker log(s), for a failure message."""
    paths = logs if isinstance(logs, tuple) else (logs,)
    return "\n".join(f"--- {p.name}\n{p.read_text()[-4000:]}" for p in paths if p.exists())


def _purge(broker_url: str) -> None:
    """Messages left in Redis by an earlier run would reach these workers first."""
    import redis

    redis.Redis.from_url(broker_url).flushdb()


def _wait(client, headers, iteration_id, until, timeout, log):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        detail = client.get(f"/api/v1/iterations/{iteration_id}", headers=headers).json()
        if detail["status"] in ("failed", "cancelled"):
            pytest.fail(f"iteration {detail['status']}: {detail['error']}\n{_tail(log)}")
        if until(detail):
            return detail
        time.sleep(0.5)
    pytest.fail(f"timed out in phase {detail['phase']}: {detail['progress']}\n{_tail(log)}")


def _environment(settings, tmp_path, **extra):
    """Settings for the API in this process and the environment of worker processes."""
    broker = f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}"
    backend = f"db+sqlite:///{tmp_path / 'results.sqlite'}"
    live = settings.model_copy(update={"broker_url": broker, "result_backend": backend})
    env = {**os.environ, **settings_variables(live), "DEXPREFS_ITERATION_POLL_SECONDS": "2", **extra}
    return live, env


def _worker(env, log, queues="sim,train", **options):
    """A solo-pool worker process (options as for ``worker_command``), output appended to ``log``."""
    return services.spawn(services.worker_command(queues, pool="solo", **options), env=env, log=log, cwd=ROOT)


def _one_iteration_and_the_start_of_the_next(client, admin, labeler, log):
    """POST an iteration, label its pairs through the HTTP API, see it done, start the next one."""
    started = time.monotonic()
    response = client.post("/api/v1/iterations", headers=admin.headers, json=BODY)
    assert response.status_code == 202, response.text
    iteration_id = response.json()["id"]
    marks = {}
    detail = _wait(client, admin.headers, iteration_id, lambda d: d["phase"] == "labeling", 240, log)
    marks["to_labeling"] = time.monotonic() - started

    answered = 0
    while answered < 4:
        shown = client.get("/api/v1/pairs/next", headers=labeler.headers)
        assert shown.status_code == 200, shown.text
        pair = shown.json()
        assert pair["left"]["video_url"] and pair["right"]["video_url"]
        label = {"pair_id": pair["pair_id"], "choice": "left", "client_token": uuid.uuid4().hex}
        assert client.post("/api/v1/labels", headers=labeler.headers, json=label).status_code == 201
        answered += 1
    assert client.get("/api/v1/pairs/next", headers=labeler.headers).status_code == 204

    detail = _wait(client, admin.headers, iteration_id, lambda d: d["status"] == "done", 120, log)
    marks["to_done"] = time.monotonic() - started
    assert all(p["state"] == "done" and p["current"] == p["total"] for p in detail["progress"])
    kinds = sorted({job["kind"] for job in detail["jobs"]})
    assert kinds == ["ppo.train_policy", "rm.train", "sim.collect_trajectories", "sim.render_trajectory"]
    assert all(job["status"] == "succeeded" for job in detail["jobs"])
    assert len([j for j in detail["jobs"] if j["kind"] == "sim.render_trajectory"]) == 8
    rms = client.get("/api/v1/reward-models", headers=admin.headers).json()
    assert [rm["status"] for rm in rms] == ["ready"]

    # The next iteration fine-tunes the first one's policies with its RM.
    second = client.post("/api/v1/iterations", headers=admin.headers, json=BODY).json()["id"]
    fine_tuned = lambda d: d["phase"] in ("collecting", "rendering", "labeling")  # noqa: E731
    child = _wait(client, admin.headers, second, fine_tuned, 120, log)
    marks["next_to_collecting"] = time.monotonic() - started - marks["to_done"]
    assert child["parent_id"] == iteration_id and child["index"] == 2
    trained = [j for j in child["jobs"] if j["kind"] == "ppo.train_policy"]
    assert len(trained) == 4 and all(j["status"] == "succeeded" for j in trained)
    assert client.post(f"/api/v1/iterations/{second}/cancel", headers=admin.headers).status_code == 200
    print("tiny iteration wall clock (s):", {k: round(v, 1) for k, v in marks.items()})
    busy: dict[str, float] = {}
    for job in detail["jobs"]:
        seconds = datetime.fromisoformat(job["finished_at"]) - datetime.fromisoformat(job["started_at"])
        busy[job["kind"]] = busy.get(job["kind"], 0.0) + seconds.total_seconds()
    print("worker busy per job kind (s):", {k: round(v, 1) for k, v in busy.items()})


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_a_tiny_iteration_runs_to_done_and_the_next_one_starts(settings, make_user, admin, tmp_path):
    from server.app import create_app

    live, env = _environment(settings, tmp_path)
    # Accounts first: creating one is a read-then-write that SQLite refuses at once (busy snapshot)
    # when the worker commits in between.
    labeler = make_user("labeler")
    log = tmp_path / "worker.log"
    worker = _worker(env, log, beat_schedule=tmp_path / "beat-schedule")
    app = create_app(live)
    try:
        with TestClient(app) as client:
            _one_iteration_and_the_start_of_the_next(client, admin, labeler, log)
    finally:
        app.state.db.dispose()
        services.stop(worker, grace=20)


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_the_same_iteration_on_redis_with_a_sim_worker_and_a_train_worker(
    settings, make_user, admin, tmp_path
):
    """Production shape: a Redis broker, one worker per queue (render machines vs GPU machines)."""
    from server.app import create_app

    if not BROKER_URL.startswith("redis://"):
        pytest.skip("needs a Redis broker: DEXPREFS_TEST_BROKER_URL=redis://... (make test sets it)")
    live, env = _environment(settings, tmp_path)
    live = live.model_copy(update={"broker_url": BROKER_URL, "result_backend": BROKER_URL})
    env |= {"DEXPREFS_BROKER_URL": BROKER_URL, "DEXPREFS_RESULT_BACKEND": BROKER_URL}
    _purge(BROKER_URL)
    labeler = make_user("labeler")
    sim_log, train_log = tmp_path / "sim-worker.log", tmp_path / "train-worker.log"
    sim_worker = _worker(env, sim_log, "sim", name="sim@%h", beat_schedule=tmp_path / "beat-schedule")
    train_worker = _worker(env, train_log, "train", name="train@%h")
    app = create_app(live)
    try:
        with TestClient(app) as client:
            _one_iteration_and_the_start_of_the_next(client, admin, labeler, (sim_log, train_log))
        # Routing: training ran only on the train worker, rollouts and rendering only on the sim worker.
        sim_text, train_text = sim_log.read_text(), train_log.read_text()
        assert "ppo.train_policy" in train_text and "rm.train" in train_text
        assert "sim.render_trajectory" in sim_text and "sim.collect_trajectories" in sim_text
        assert "ppo.train_policy[" not in sim_text and "sim.render_trajectory[" not in train_text
    finally:
        app.state.db.dispose()
        services.stop(sim_worker, train_worker, grace=20)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_worker_killed_during_ppo_leaves_the_job_to_be_sent_again(settings, make_user, admin, tmp_path):
    from server.app import create_app

    live, env = _environment(settings, tmp_path, DEXPREFS_STALE_JOB_SECONDS="12")
    labeler = make_user("labeler")
    log = tmp_path / "worker.log"
    beat = services.spawn(services.beat_command(tmp_path / "beat-schedule"), env=env, log=log, cwd=ROOT)
    first = _worker(env, log)
    second = None
    app = create_app(live)
    # Long enough (a few seconds) that the kill lands mid-run; checkpoints every 4 to resume from.
    body = BODY | {
        "tasks": ["HandOver"],
        "pairs_per_batch": 2,
        "ppo": TINY_PPO | {"total_iterations": 40, "checkpoint_every": 4},
    }
    try:
        with TestClient(app) as client:
            iteration_id = client.post("/api/v1/iterations", headers=admin.headers, json=body).json()["id"]

            def training(detail):
                return any(j["status"] == "running" and 4 < j["current"] < 30 for j in detail["jobs"])

            detail = _wait(client, admin.headers, iteration_id, training, 120, log)
            (killed,) = [j for j in detail["jobs"] if j["status"] == "running"]
            first.send_signal(signal.SIGKILL)
            first.wait(10)
            job = client.get(f"/api/v1/iterations/{iteration_id}", headers=admin.headers).json()["jobs"]
            assert next(j for j in job if j["id"] == killed["id"])["status"] == "running"  # left behind
            second = _worker(env, log)

            labeling = lambda d: d["phase"] == "labeling"  # noqa: E731
            detail = _wait(client, admin.headers, iteration_id, labeling, 180, log)
            job = next(j for j in detail["jobs"] if j["id"] == killed["id"])
            assert job["status"] == "succeeded" and job["attempts"] == 2
            assert "heartbeat stopped" in job["message"]
            # ... and the iteration still completes.
            for _ in range(2):
                pair = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
                label = {"pair_id": pair["pair_id"], "choice": "right", "client_token": uuid.uuid4().hex}
                assert client.post("/api/v1/labels", headers=labeler.headers, json=label).status_code == 201
            detail = _wait(client, admin.headers, iteration_id, lambda d: d["status"] == "done", 120, log)
            assert all(j["status"] == "succeeded" for j in detail["jobs"])
    finally:
        app.state.db.dispose()
        services.stop(*(p for p in (second, first, beat) if p is not None), grace=20)
