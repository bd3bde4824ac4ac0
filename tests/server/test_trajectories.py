from __future__ import annotations

import io

import numpy as np
import pytest
from sqlalchemy import func, select

from server.db.models import Policy, Trajectory
from tests.conftest import FAKE_MP4, npz_bytes


def _post(client, headers, arrays: bytes, video: bytes | None = FAKE_MP4, task: str = "HandOver", **data):
    files = {"arrays": ("a.npz", arrays, "application/octet-stream")}
    if video is not None:
        files["video"] = ("v.mp4", video, "video/mp4")
    return client.post("/api/v1/trajectories", headers=headers, data={"task": task, **data}, files=files)


def _stored(db, settings) -> tuple[int, list]:
    with db.session() as session:
        rows = session.scalar(select(func.count(Trajectory.id)))
    files = (
        [p for p in settings.artifacts_dir.rglob("*") if p.is_file()]
        if settings.artifacts_dir.exists()
        else []
    )
    return rows, files


def test_upload_stores_row_arrays_and_video(client, admin, db, settings):
    arrays = npz_bytes(
        length=30, n_hands=2, reward=np.full(30, 0.5, np.float32), success=np.r_[np.zeros(29), 1]
    )
    response = _post(client, admin.headers, arrays, policy="my-sim-policy")
    assert response.status_code == 201
    body = response.json()
    assert body["task"] == "HandOver" and body["length"] == 30
    detail = client.get(f"/api/v1/trajectories/{body['id']}", headers=admin.headers).json()
    assert detail["n_hands"] == 2 and detail["success"] is True
    assert detail["episode_return"] == pytest.approx(15.0)
    assert detail["video_status"] == "ready" and detail["video_url"].startswith("/media/trajectories/")
    downloaded = client.get(detail["arrays_url"], headers=admin.headers)
    assert downloaded.content == arrays
    with db.session() as session:
        policy = session.get(Policy, session.get(Trajectory, body["id"]).policy_id)
        assert (policy.name, policy.kind.value, policy.task) == ("my-sim-policy", "external", "HandOver")


def test_webm_and_single_hand_are_accepted(client, admin):
    webm = b"\x1a\x45\xdf\xa3\x9f\x42\x86\x81\x01\x42\xf7\x81\x01\x42\x82\x84webm" + b"\x00" * 64
    response = _post(client, admin.headers, npz_bytes(length=5, n_hands=1), video=webm, task="ShadowHand")
    assert response.status_code == 201
    detail = client.get(f"/api/v1/trajectories/{response.json()['id']}", headers=admin.headers).json()
    assert detail["video_url"].split("?")[0].endswith(".webm") and detail["n_hands"] == 1


def _npz(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


JP = np.zeros((10, 2, 24), np.float32)
AC = np.zeros((10, 2, 20), np.float32)


@pytest.mark.parametrize(
    ("arrays", "video", "message"),
    [
        (b"this is not a zip", FAKE_MP4, "not a readable .npz"),
        (_npz(actions=AC), FAKE_MP4, "missing 'joint_pos'"),
        (
            _npz(joint_pos=np.zeros((10, 2, 23), np.float32), actions=AC),
            FAKE_MP4,
            "joint_pos must have shape",
        ),
        (
            _npz(joint_pos=np.zeros((10, 3, 24), np.float32), actions=AC),
            FAKE_MP4,
            "joint_pos must have shape",
        ),
        (_npz(joint_pos=JP, actions=np.zeros((9, 2, 20), np.float32)), FAKE_MP4, "actions must have shape"),
        (_npz(joint_pos=JP, actions=AC, qpos=np.zeros((11, 55))), FAKE_MP4, "qpos must have shape [H=10"),
        (_npz(joint_pos=JP, actions=AC, reward=np.zeros(4)), FAKE_MP4, "reward must have shape"),
        (_npz(joint_pos=np.full((10, 2, 24), np.nan, np.float32), actions=AC), FAKE_MP4, "NaN"),
        (_npz(joint_pos=JP, actions=AC), b"GIF89a not a video at all", "not an MP4 or WebM"),
    ],
)
def test_bad_uploads_are_422_naming_the_problem_and_store_nothing(
    client, admin, db, settings, arrays, video, message
):
    before = _stored(db, settings)
    response = _post(client, admin.headers, arrays, video=video)
    assert response.status_code == 422
    assert message in response.json()["detail"]
    assert _stored(db, settings) == before


def _zip_with(members: dict[str, bytes], compression: int = 0) -> bytes:
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _unknown_compression_npz() -> bytes:
    """A valid .npz whose headers name compression method 99, which zipfile cannot read."""
    data = bytearray(_zip_with({"joint_pos.npy": _npy(JP), "actions.npy": _npy(AC)}))
    for signature, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):  # local and central headers
        start = data.find(signature)
        while start != -1:
            data[start + offset : start + offset + 2] = (99).to_bytes(2, "little")
            start = data.find(signature, start + 4)
    return bytes(data)


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


@pytest.mark.parametrize(
    ("arrays", "message"),
    [
        (_zip_with({"joint_pos.npy": _npy(JP), "notes.txt": b"hello"}), "member 'notes.txt' is not a .npy"),
        (_zip_with({"joint_pos.npy": b"not an array", "actions.npy": _npy(AC)}), "not a readable .npy array"),
        (_unknown_compression_npz(), "unsupported zip compression"),
    ],
)
def test_malformed_npz_members_are_422_and_store_nothing(client, admin, db, settings, arrays, message):
    before = _stored(db, settings)
    response = _post(client, admin.headers, arrays, video=FAKE_MP4)
    assert response.status_code == 422, response.text
    assert message in response.json()["detail"]
    assert _stored(db, settings) == before


def test_an_npz_that_unpacks_past_the_limit_is_422(client, admin, db, settings, app):
    import zipfile

    app.state.settings.max_npz_uncompressed_mb = 1
    big = _zip_with(
        {"joint_pos.npy": _npy(np.zeros((6000, 2, 24), np.float32)), "actions.npy": _npy(AC)},
        compression=zipfile.ZIP_DEFLATED,
    )
    assert len(big) < 100_000  # zeros deflate to almost nothing; the directory says 2.3 MB
    before = _stored(db, settings)
    response = _post(client, admin.headers, big, video=FAKE_MP4)
    assert response.status_code == 422 and "unpacks to" in response.json()["detail"], response.text
    assert _stored(db, settings) == before


def test_bad_task_name_is_422(client, admin):
    response = _post(client, admin.headers, npz_bytes(), task="../etc")
    assert response.status_code == 422 and "task" in response.json()["detail"]


def test_labeler_sees_only_trajectories_of_the_pair_they_hold(client, make_user, make_batch, upload):
    _batch, pairs = make_batch(n_pairs=1)
    outsider = upload(seed=99)
    labeler = make_user("labeler")
    a, b = pairs[0]
    assert client.get(f"/api/v1/trajectories/{a}", headers=labeler.headers).status_code == 404
    assert client.get("/api/v1/pairs/next", headers=labeler.headers).status_code == 200
    for trajectory_id in (a, b):
        assert client.get(f"/api/v1/trajectories/{trajectory_id}", headers=labeler.headers).status_code == 200
        assert (
            client.get(f"/api/v1/trajectories/{trajectory_id}/arrays", headers=labeler.headers).status_code
            == 200
        )
    assert client.get(f"/api/v1/trajectories/{outsider}", headers=labeler.headers).status_code == 404
    assert client.get(f"/api/v1/trajectories/{outsider}/arrays", headers=labeler.headers).status_code == 404
    assert client.get("/api/v1/trajectories/424242", headers=labeler.headers).status_code == 404
