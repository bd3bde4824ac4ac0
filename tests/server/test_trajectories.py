from __future__ import annotations

import io

import numpy as np
import pytest
from sqlalchemy import func, select

from server.db.models import Policy, Trajectory
from tests.conftest import mp4_clip, npz_bytes

CLIP10 = mp4_clip(10)
"""A real clip for the 10-step arrays below."""


def _post(client, headers, arrays: bytes, video: bytes | None = None, task: str = "HandOver", **data):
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
    response = _post(client, admin.headers, arrays, video=mp4_clip(30), policy="my-sim-policy")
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


def _webm_clip(frames: int, fps: int = 30) -> bytes:
    import av

    buffer = io.BytesIO()
    with av.open(buffer, mode="w", format="webm") as container:
        stream = container.add_stream("libvpx-vp9", rate=fps)
        stream.width, stream.height, stream.pix_fmt = 32, 24, "yuv420p"
        for i in range(frames):
            image = np.full((24, 32, 3), 20 * i, np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return buffer.getvalue()


def test_webm_and_single_hand_are_accepted(client, admin):
    webm = _webm_clip(5)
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
        (b"this is not a zip", CLIP10, "not a readable .npz"),
        (_npz(actions=AC), CLIP10, "missing 'joint_pos'"),
        (
            _npz(joint_pos=np.zeros((10, 2, 23), np.float32), actions=AC),
            CLIP10,
            "joint_pos must have shape",
        ),
        (
            _npz(joint_pos=np.zeros((10, 3, 24), np.float32), actions=AC),
            CLIP10,
            "joint_pos must have shape",
        ),
        (_npz(joint_pos=JP, actions=np.zeros((9, 2, 20), np.float32)), CLIP10, "actions must have shape"),
        (_npz(joint_pos=JP, actions=AC, qpos=np.zeros((11, 55))), CLIP10, "qpos must have shape [H=10"),
        (_npz(joint_pos=JP, actions=AC, reward=np.zeros(4)), CLIP10, "reward must have shape"),
        (_npz(joint_pos=np.full((10, 2, 24), np.nan, np.float32), actions=AC), CLIP10, "NaN"),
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
    response = _post(client, admin.headers, arrays, video=CLIP10)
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
    response = _post(client, admin.headers, big, video=CLIP10)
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


def _refused(client, admin, db, settings, arrays: bytes, video: bytes | None, **data) -> str:
    """POST the upload, assert a 422 that stored nothing, and return its message."""
    before = _stored(db, settings)
    response = _post(client, admin.headers, arrays, video=video, **data)
    assert response.status_code == 422, response.text
    assert _stored(db, settings) == before
    return response.text


def _with(name: str, index: tuple[int, ...], value: float) -> np.ndarray:
    array = (JP if name == "joint_pos" else AC).copy()
    array[index] = value
    return array


@pytest.mark.parametrize(
    ("members", "message"),
    [
        (
            {"actions": _with("actions", (3, 1, 7), 1e30)},
            "arrays: actions must lie in [-1, 1], found 1e+30 at step 3",
        ),
        (
            {"actions": _with("actions", (0, 0, 0), -1.5)},
            "arrays: actions must lie in [-1, 1], found -1.5 at step 0",
        ),
        (
            {"joint_pos": _with("joint_pos", (9, 0, 23), 1e30)},
            "arrays: joint_pos must lie in [-1, 1], found 1e+30",
        ),
        ({"actions": _with("actions", (2, 0, 0), np.inf)}, "arrays: actions contains NaN or infinite values"),
        ({"qpos": np.full((10, 55), -np.inf)}, "arrays: qpos contains NaN or infinite values"),
        ({"qvel": np.full((10, 54), np.nan)}, "arrays: qvel contains NaN or infinite values"),
        ({"reward": np.full(10, np.nan, np.float32)}, "arrays: reward contains NaN or infinite values"),
        ({"reward": np.full(10, 1e308)}, "arrays: reward sums to a non-finite episode return"),
        ({"notes": np.array([0.0, np.nan])}, "arrays: notes contains NaN or infinite values"),
    ],
)
def test_values_outside_the_contract_are_422_naming_the_array(client, admin, db, settings, members, message):
    arrays = {"joint_pos": JP, "actions": AC} | members
    assert message in _refused(client, admin, db, settings, _npz(**arrays), CLIP10)


def test_the_contract_bounds_themselves_are_accepted(client, admin):
    edges = np.where(np.arange(10 * 2 * 20).reshape(10, 2, 20) % 2 == 0, -1.0, 1.0).astype(np.float32)
    arrays = _npz(joint_pos=np.ones((10, 2, 24), np.float32), actions=edges, qpos=np.full((10, 55), 1e30))
    response = _post(client, admin.headers, arrays, video=CLIP10)
    assert response.status_code == 201, response.text  # qpos has no contract range, only finiteness


def _mp4_with(codec: str, frames: int, streams: int = 1) -> bytes:
    import av

    buffer = io.BytesIO()
    with av.open(buffer, mode="w", format="mp4") as container:
        outputs = [container.add_stream(codec, rate=30) for _ in range(streams)]
        for stream in outputs:
            stream.width, stream.height, stream.pix_fmt = 32, 24, "yuv420p"
        for i in range(frames):
            image = np.full((24, 32, 3), 10 * i, np.uint8)
            for stream in outputs:
                for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                    container.mux(packet)
        for stream in outputs:
            for packet in stream.encode():
                container.mux(packet)
    return buffer.getvalue()


def _ftyp_and_random_bytes() -> bytes:
    return b"\x00\x00\x00\x18ftypisom\x00\x00\x02\x00isomiso2" + np.random.default_rng(0).bytes(4096)


@pytest.mark.parametrize(
    ("video", "data", "message"),
    [
        (_ftyp_and_random_bytes(), {}, "video: not a readable MP4 clip"),
        (CLIP10[: len(CLIP10) // 2], {}, "video: "),
        (mp4_clip(20), {}, "video: has 20 frames, but the arrays have H = 10 steps"),
        (mp4_clip(8), {}, "video: has 8 frames, but the arrays have H = 10 steps"),
        (CLIP10, {"fps": "60"}, "video: its frames span 0.333 s, but H = 10 steps at 60 fps last 0.167 s"),
        (mp4_clip(10, fps=15), {}, "video: its frames span 0.667 s, but H = 10 steps at 30 fps last 0.333 s"),
        (_mp4_with("libx264", 10, streams=2), {}, "video: has 2 video streams, needs exactly one"),
        (_mp4_with("mpeg4", 10), {}, "video: codec mpeg4 is not one of av1, h264, vp8, vp9"),
    ],
)
def test_videos_that_do_not_fit_are_422_naming_the_video(client, admin, db, settings, video, data, message):
    assert message in _refused(client, admin, db, settings, _npz(joint_pos=JP, actions=AC), video, **data)


@pytest.mark.parametrize(("frames", "fps"), [(9, 30), (11, 30), (10, 60)])
def test_a_video_within_one_frame_at_the_stated_fps_is_accepted(client, admin, frames, fps):
    response = _post(
        client, admin.headers, _npz(joint_pos=JP, actions=AC), video=mp4_clip(frames, fps), fps=fps
    )
    assert response.status_code == 201, response.text


@pytest.mark.parametrize("fps", ["0", "-30", "nan", "inf", "fast"])
def test_a_bad_fps_is_422_naming_it(client, admin, db, settings, fps):
    assert "fps" in _refused(client, admin, db, settings, _npz(joint_pos=JP, actions=AC), CLIP10, fps=fps)


def test_probing_a_video_imports_neither_torch_nor_mujoco(tmp_path):
    import subprocess
    import sys

    (tmp_path / "clip.mp4").write_bytes(CLIP10)
    script = (
        "import sys; from pathlib import Path; import server.app\n"
        "from server.services.videos import probe_video\n"
        f"print(probe_video(Path({str(tmp_path / 'clip.mp4')!r}).read_bytes(), '.mp4', 10, 30.0).frames)\n"
        "print(sorted(m for m in ('torch', 'mujoco', 'sim', 'worker') if m in sys.modules))\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["10", "[]"]
