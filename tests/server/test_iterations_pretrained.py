"""Originals that start from a pretrained checkpoint (``originals_from``): what the API accepts
and what it refuses, naming the field."""

from __future__ import annotations

import json

from server.artifacts import ArtifactStore
from server.db.models import Iteration

BODY = {"tasks": ["HandOver"], "seeds_per_task": 2, "ppo": {"total_iterations": 4}, "pairs_per_batch": 3}


def _checkpoint(settings, relative: str, task: str = "HandOver") -> None:
    folder = ArtifactStore(settings.artifacts_dir).path(relative)
    folder.mkdir(parents=True)
    (folder / "model.safetensors").write_bytes(b"weights")
    (folder / "state.json").write_text("{}")
    (folder / "config.json").write_text(json.dumps({"task": task}))


def test_pretrained_originals_need_a_checkpoint_of_the_task_in_the_store(client, admin, settings, db):
    post = lambda body: client.post("/api/v1/iterations", headers=admin.headers, json=body)  # noqa: E731
    _checkpoint(settings, "pretrained/HandOver")
    _checkpoint(settings, "pretrained/Pen", task="Pen")
    (ArtifactStore(settings.artifacts_dir).path("pretrained/half")).mkdir(parents=True)

    def refused(originals_from: dict[str, str], body: dict = BODY) -> str:
        response = post(body | {"originals_from": originals_from})
        assert response.status_code == 422, response.text
        return response.json()["detail"]

    assert refused({"Pen": "pretrained/Pen"}).endswith("'Pen' is not one of this iteration's tasks")
    assert refused({"HandOver": "../outside"}).startswith(
        "originals_from.HandOver: path '../outside' is not inside"
    )
    assert refused({"HandOver": "pretrained/half"}) == (
        "originals_from.HandOver: 'pretrained/half' is not a policy checkpoint folder in the artifact "
        "store (no model.safetensors, config.json, state.json)"
    )
    assert refused({"HandOver": "pretrained/Pen"}) == (
        "originals_from.HandOver: 'pretrained/Pen' is a policy of 'Pen', not 'HandOver'"
    )
    assert "originals_from.HandOver: a path of 1-500" in refused({"HandOver": ""})
    assert "cannot be read in the artifact store: File name too long" in refused({"HandOver": "x" * 300})

    accepted = post(BODY | {"originals_from": {"HandOver": "pretrained/HandOver"}})
    assert accepted.status_code == 202, accepted.text
    first = accepted.json()["id"]
    stored = client.get(f"/api/v1/iterations/{first}", headers=admin.headers).json()
    assert stored["config"]["originals_from"] == {"HandOver": "pretrained/HandOver"}
    with db.session() as session:
        session.get(Iteration, first).status = "done"
        session.commit()
    detail = refused({"HandOver": "pretrained/HandOver"})
    assert detail.startswith(f"originals_from: this iteration fine-tunes iteration {first}'s policies")
    assert (
        post(BODY | {"originals_from": {"HandOver": "pretrained/HandOver"}, "from_scratch": True}).status_code
        == 202
    )


def test_the_checkpoint_files_the_api_checks_are_the_ones_the_trainer_writes():
    from server.artifacts import CHECKPOINT_FILES
    from worker.training.ppo import checkpoints

    assert set(CHECKPOINT_FILES) == {checkpoints.MODEL_FILE, checkpoints.CONFIG_FILE, checkpoints.STATE_FILE}
