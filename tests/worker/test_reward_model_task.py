"""Labels from the database through the RM trainer, and the researcher's download."""

from __future__ import annotations

import io
import uuid
import zipfile

import numpy as np
import pytest
import torch
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Pair, RewardModel
from tests.conftest import Account
from worker.reward_models import labelled_pairs, train_reward_model_row
from worker.training.rm.synthetic import mean_jerk, smooth_trajectory

TINY = {"max_steps": 120, "batch_size": 256, "eval_every": 40, "lr_step_size": 1000}


def _upload(client, admin: Account, trajectory) -> int:
    buffer = io.BytesIO()
    np.savez(buffer, joint_pos=trajectory.joint_pos, actions=trajectory.actions)
    files = {"arrays": ("a.npz", buffer.getvalue(), "application/octet-stream")}
    response = client.post(
        "/api/v1/trajectories", headers=admin.headers, data={"task": "HandOver"}, files=files
    )
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.mark.slow
def test_rm_trains_on_labels_from_the_api_and_downloads_as_torchscript(
    client, admin, make_user, db, settings, tmp_path
):
    rng = np.random.default_rng(0)
    trajectories = [smooth_trajectory(rng, 40, n_hands=2, noise=float(s)) for s in rng.uniform(0.0, 0.3, 24)]
    ids = [_upload(client, admin, t) for t in trajectories]
    jerk = {tid: mean_jerk(t) for tid, t in zip(ids, trajectories, strict=True)}
    pairs = [[ids[i], ids[j]] for i in range(len(ids)) for j in range(i + 1, len(ids))][:120]
    assert (
        client.post(
            "/api/v1/batches", headers=admin.headers, json={"purpose": "train", "pairs": pairs}
        ).status_code
        == 201
    )

    teacher = make_user("labeler")
    while (shown := client.get("/api/v1/pairs/next", headers=teacher.headers)).status_code == 200:
        body = shown.json()
        left, right = body["left"]["trajectory_id"], body["right"]["trajectory_id"]
        choice = "left" if jerk[left] < jerk[right] else "right"  # the smoother one wins
        payload = {"pair_id": body["pair_id"], "choice": choice, "client_token": uuid.uuid4().hex}
        assert client.post("/api/v1/labels", headers=teacher.headers, json=payload).status_code == 201

    store = ArtifactStore(settings.artifacts_dir)
    labels = labelled_pairs(db, store)
    assert len(labels) == 120
    with db.session() as session:
        ab = {p.id: (p.trajectory_a_id, p.trajectory_b_id) for p in session.scalars(select(Pair))}
    for label in labels:  # the target follows the preferred trajectory, never the shown side
        a_id, b_id = ab[label.pair_id]
        assert label.choice == ("a" if jerk[a_id] < jerk[b_id] else "b")
        assert label.labeler == teacher.id

    with db.session() as session:
        row = RewardModel(config=TINY, status="created")
        session.add(row)
        session.commit()
        rm_id = row.id
    steps: list[tuple[int, int]] = []
    metrics = train_reward_model_row(db, store, rm_id, progress=lambda i, n: steps.append((i, n)))
    assert steps and "val_pair_accuracy" in metrics
    assert train_reward_model_row(db, store, rm_id) == metrics  # done: not trained again

    listed = client.get("/api/v1/reward-models", headers=admin.headers).json()
    assert listed[0]["status"] == "ready" and listed[0]["download_url"].endswith(f"/{rm_id}/download")
    download = client.get(listed[0]["download_url"], headers=admin.headers)
    assert download.status_code == 200
    with zipfile.ZipFile(io.BytesIO(download.content)) as archive:
        names = {name.split("/")[-1] for name in archive.namelist()}
        assert {"reward_model.pt", "reward_model.safetensors", "config.json"} <= names
        archive.extractall(tmp_path)
    module = torch.jit.load(str(tmp_path / f"reward-model-{rm_id}" / "reward_model.pt"))
    scores = module(torch.zeros(3, 352))
    assert scores.shape == (3,) and torch.all(scores.abs() <= 1)


def test_labeler_model_estimates_reach_the_row_and_the_quality_report(client, admin, make_user, db, settings):
    rng = np.random.default_rng(1)
    ids = [_upload(client, admin, smooth_trajectory(rng, 20, n_hands=2, noise=0.1)) for _ in range(6)]
    pairs = [[ids[i], ids[j]] for i in range(6) for j in range(i + 1, 6)]
    body = {"purpose": "train", "pairs": pairs, "labels_per_pair": 2}
    assert client.post("/api/v1/batches", headers=admin.headers, json=body).status_code == 201
    ana, bo = make_user("labeler"), make_user("labeler")
    for account, choice in ((ana, "left"), (bo, "right")):
        while (shown := client.get("/api/v1/pairs/next", headers=account.headers)).status_code == 200:
            payload = {"pair_id": shown.json()["pair_id"], "choice": choice, "client_token": uuid.uuid4().hex}
            assert client.post("/api/v1/labels", headers=account.headers, json=payload).status_code == 201

    with db.session() as session:
        row = RewardModel(config={**TINY, "max_steps": 8, "eval_every": 4, "labeler_model": "mistake"})
        session.add(row)
        session.commit()
        rm_id = row.id
    metrics = train_reward_model_row(db, ArtifactStore(settings.artifacts_dir), rm_id)
    estimates = metrics["labeler_model"]
    assert estimates["model"] == "mistake" and {r["labeler_id"] for r in estimates["labelers"]} == {
        ana.id,
        bo.id,
    }
    eps = {r["labeler_id"]: r["eps"] for r in estimates["labelers"]}

    report = client.get("/api/v1/reports/labelers", headers=admin.headers).json()
    assert report["labeler_model"] == {
        "reward_model_id": rm_id,
        "iteration_id": None,
        "labeler_model": "mistake",
    }
    shown = {r["labeler_id"]: r["rm_flip_probability"] for r in report["labelers"]}
    assert shown == pytest.approx(eps) and all(0 <= v < 0.5 for v in shown.values())


def test_download_of_unknown_or_unready_model(client, admin, db):
    assert client.get("/api/v1/reward-models/5/download", headers=admin.headers).status_code == 404
    with db.session() as session:
        session.add(RewardModel(config={}, status="training"))
        session.commit()
    response = client.get("/api/v1/reward-models/1/download", headers=admin.headers)
    assert response.status_code == 409 and "not ready" in response.json()["detail"]
