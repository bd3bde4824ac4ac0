from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pandas as pd
from sqlalchemy import select

from server.db.models import Label


def _label_everything(client, labeler, choice="left"):
    while (response := client.get("/api/v1/pairs/next", headers=labeler.headers)).status_code == 200:
        pair = response.json()
        body = {
            "pair_id": pair["pair_id"],
            "choice": choice,
            "client_token": f"t{pair['pair_id']:08d}",
            "tags": ["other"],
        }
        assert client.post("/api/v1/labels", headers=labeler.headers, json=body).status_code == 201


def test_export_zip_holds_tables_arrays_and_card_matching_the_database(
    client, admin, make_user, make_batch, db
):
    batch_id, pairs = make_batch(n_pairs=4, labels_per_pair=2)
    other_batch, _ = make_batch(n_pairs=2)
    for _ in range(2):
        _label_everything(client, make_user("labeler"), choice="right")

    response = client.get(
        f"/api/v1/exports/preferences?batch={batch_id}&format=parquet", headers=admin.headers
    )
    assert response.status_code == 200 and response.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    names = set(archive.namelist())
    assert {
        "labels.parquet",
        "pairs.parquet",
        "trajectories.parquet",
        "policies.parquet",
        "configs.json",
        "metadata.json",
        "README.md",
    } <= names

    labels = pd.read_parquet(io.BytesIO(archive.read("labels.parquet")))
    with db.session() as session:
        stored = session.scalars(select(Label).order_by(Label.id)).all()
    in_batch = {p for p in pd.read_parquet(io.BytesIO(archive.read("pairs.parquet")))["pair_id"]}
    expected = [lab for lab in stored if lab.pair_id in in_batch]
    assert len(labels) == len(expected) == 8
    assert labels["label_id"].tolist() == [lab.id for lab in expected]
    assert labels["preferred_trajectory_id"].tolist() == [lab.preferred_trajectory_id for lab in expected]
    assert (labels["preferred_trajectory_id"] == labels["right_trajectory_id"]).all()
    assert labels["tags"].map(list).tolist() == [["other"]] * 8

    trajectories = pd.read_parquet(io.BytesIO(archive.read("trajectories.parquet")))
    expected_ids = sorted({t for pair in pairs for t in pair})
    assert trajectories["trajectory_id"].tolist() == expected_ids
    for trajectory_id in expected_ids:
        arrays = np.load(io.BytesIO(archive.read(f"arrays/{trajectory_id}.npz")))
        assert arrays["joint_pos"].shape == (12, 2, 24)

    metadata = json.loads(archive.read("metadata.json"))
    assert metadata["batch_id"] == batch_id and metadata["counts"]["labels"] == 8
    assert "labels.parquet" in archive.read("README.md").decode()
    assert other_batch != batch_id


def test_export_of_unknown_batch_is_404(client, admin):
    assert client.get("/api/v1/exports/preferences?batch=999", headers=admin.headers).status_code == 404
    assert client.get("/api/v1/exports/preferences?format=csv", headers=admin.headers).status_code == 422


def test_export_carries_the_newest_rm_labeler_estimates(client, admin, make_user, make_batch, db):
    from server.db.models import RewardModel

    make_batch(n_pairs=2, labels_per_pair=2)
    ana, bo = make_user("labeler"), make_user("labeler")
    for account in (ana, bo):
        _label_everything(client, account)

    def labelers_and_metadata():
        response = client.get("/api/v1/exports/preferences", headers=admin.headers)
        archive = zipfile.ZipFile(io.BytesIO(response.content))
        table = pd.read_parquet(io.BytesIO(archive.read("labelers.parquet"))).set_index("labeler_id")
        return table, json.loads(archive.read("metadata.json"))

    table, metadata = labelers_and_metadata()
    assert metadata["labeler_model"] is None and table["rm_flip_probability"].isna().all()
    assert "rm_temperature" in metadata["tables"]["labelers.parquet"]

    estimates = {
        "model": "mistake",
        "parameter": "eps",
        "labelers": [{"labeler_id": bo.id, "labels": 2, "eps": 0.25}],
    }
    with db.session() as session:
        row = RewardModel(status="ready", metrics={"labeler_model": estimates})
        session.add(row)
        session.commit()
        rm_id = row.id
    table, metadata = labelers_and_metadata()
    assert metadata["labeler_model"] == {"reward_model_id": rm_id, "model": "mistake"}
    assert table.loc[bo.id, "rm_flip_probability"] == 0.25
    assert pd.isna(table.loc[ana.id, "rm_flip_probability"]) and table["rm_temperature"].isna().all()
