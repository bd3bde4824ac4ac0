"""Rendering, camera fitting, replay and encoding (in this process, on the auto-selected GL backend)."""

from __future__ import annotations

import math
from pathlib import Path

import av
import mujoco
import numpy as np
import pytest

import sim
from sim import gl as gl_mod
from sim.cameras import CameraPreset, RenderConfig, camera_for_task, fit_camera, moving_geoms, rest_pose
from sim.encoding import VideoConfig, VideoWriter, encode_frames, probe_clip
from sim.gl import RenderBackendError, missing_packages, select_backend
from sim.render import Renderer, reference_scene, render_frames
from sim.video import render_clip

SMALL = RenderConfig(width=320, height=240)
HAS_REGISTRY = hasattr(sim, "list_tasks") and hasattr(sim, "build_model")
REGISTRY_REASON = (
    "sim.list_tasks/sim.build_model are not in this checkout yet (the task registry is built separately)"
)


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return reference_scene()


@pytest.fixture(scope="module")
def trajectory(scene: mujoco.MjModel) -> tuple[np.ndarray, list[np.ndarray]]:
    """Simulate 40 control steps at 60 Hz with random finger targets; keep qpos and the simulator's own
    frame of every step (rendered from the live MjData after mj_forward)."""
    m = scene
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    lo, hi = m.actuator_ctrlrange.T
    n_sub = round((1 / 60) / m.opt.timestep)
    qs: list[np.ndarray] = []
    frames: list[np.ndarray] = []
    with Renderer(m, SMALL) as r:
        r.fit(rest_pose(m))
        for t in range(40):
            if t % 10 == 0:
                d.ctrl[:] = rng.uniform(lo, hi)
            for _ in range(n_sub):
                mujoco.mj_step(m, d)
            mujoco.mj_forward(m, d)
            qs.append(d.qpos.copy())
            frames.append(r.render_data(d))
    return np.array(qs), frames


def _project(
    model: mujoco.MjModel, data: mujoco.MjData, cam: mujoco.MjvCamera, aspect: float, points: np.ndarray
) -> np.ndarray:
    """Normalised image coordinates in [-1, 1] (x right, y up) of world points, for MuJoCo's own
    camera (``mjv_updateScene`` computes it; no GL needed)."""
    scn = mujoco.MjvScene(model, 2000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
    glcam = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])
    fwd, up = np.array(glcam.forward), np.array(glcam.up)
    right = np.cross(fwd, up)
    ty = glcam.frustum_top / glcam.frustum_near
    v = points - np.array(glcam.pos)
    z = v @ fwd
    assert np.all(z > 0), "a point is behind the camera"
    return np.stack([(v @ right) / z / (ty * aspect), (v @ up) / z / ty], axis=1)


def test_backend_is_headless_and_reported() -> None:
    be = select_backend()
    assert be in ("egl", "osmesa")
    assert gl_mod.active_backend() == be
    assert missing_packages("egl") == []  # this machine has libegl1 libegl-mesa0 libgl1-mesa-dri
    assert missing_packages("osmesa") == []  # and libosmesa6


def test_non_blank_frame(scene: mujoco.MjModel) -> None:
    with Renderer(scene, SMALL) as r:
        img = r.render_qpos(rest_pose(scene))
        r._opt.geomgroup[:] = 0  # same camera and lights, no geoms: the background
        bg = r.render_qpos(rest_pose(scene))
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    differ = np.any(img != bg, axis=-1).mean()
    assert differ > 0.03, f"only {differ:.1%} of pixels differ from the background"
    assert len(np.unique(bg.reshape(-1, 3), axis=0)) < len(np.unique(img.reshape(-1, 3), axis=0))


def test_renderers_sharing_a_thread_each_draw_their_own_frame(scene: mujoco.MjModel) -> None:
    """Each renderer binds its own GL context before drawing: with another renderer made (and one
    closed) on the same thread in between, a frame is pixel-equal to the one drawn alone."""
    pose = rest_pose(scene)
    with Renderer(scene, SMALL) as first:
        alone = first.render_qpos(pose)
        with Renderer(scene, RenderConfig(width=160, height=120)) as second:
            small = second.render_qpos(pose)
            np.testing.assert_array_equal(first.render_qpos(pose), alone)
            np.testing.assert_array_equal(second.render_qpos(pose), small)
        np.testing.assert_array_equal(first.render_qpos(pose), alone)  # after the other one is freed


def test_fitted_camera_keeps_moving_geoms_in_view(scene: mujoco.MjModel) -> None:
    geoms = moving_geoms(scene)
    names = {mujoco.mj_id2name(scene, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in geoms}
    assert "object" in names and "robot0:V_ffdistal" in names and "rh1_robot0:V_thdistal" in names
    with Renderer(scene, SMALL) as r:
        r.render_qpos(rest_pose(scene))
        assert r.fitted is not None
        xy = _project(r.model, r.data, r.fitted.to_mjv(), 320 / 240, np.array(r.data.geom_xpos[geoms]))
    assert np.all(np.abs(xy) < 1.0), f"max |ndc| {np.abs(xy).max():.3f}"
    assert np.abs(xy).max() > 0.5, "the fit is far too loose"  # the hands fill the view


def test_fit_is_deterministic_and_side_on(scene: mujoco.MjModel) -> None:
    a = fit_camera(scene, CameraPreset(), rest_pose(scene))
    b = fit_camera(scene, CameraPreset(), rest_pose(scene))
    assert a == b
    # the hands face each other along y: the auto azimuth looks along +-x (perpendicular to them)
    assert min(abs(a.azimuth), abs(abs(a.azimuth) - 180.0)) < 10.0
    assert a.elevation == -25.0
    fixed = fit_camera(scene, CameraPreset(azimuth=30.0, distance=2.0, lookat=(1.0, 0.5, 0.2)))
    assert (fixed.azimuth, fixed.distance, fixed.lookat) == (30.0, 2.0, (1.0, 0.5, 0.2))
    closer = fit_camera(scene, CameraPreset(zoom=0.5), rest_pose(scene))
    assert closer.distance == pytest.approx(a.distance * 0.5)


def test_camera_for_task_lookup() -> None:
    assert camera_for_task("ShadowHandOver") is camera_for_task("shadow_hand_over")
    assert camera_for_task("ShadowHandOver-v0") is camera_for_task("shadowhandover")
    assert camera_for_task("no-such-task") == CameraPreset()
    custom = CameraPreset(azimuth=10.0)
    assert camera_for_task("mine", {"mine": custom}) is custom


def test_replay_reproduces_simulator_frames_pixel_equal(
    scene: mujoco.MjModel, trajectory: tuple[np.ndarray, list[np.ndarray]]
) -> None:
    qpos, sim_frames = trajectory
    with Renderer(scene, SMALL) as r:
        r.fit(rest_pose(scene))
        replay = r.render_sequence(qpos)
        assert r.data.time == 0.0  # replay never steps the physics
    assert replay is not None and replay.shape == (len(qpos), 240, 320, 3)
    for i, f in enumerate(sim_frames):
        assert np.array_equal(replay[i], f), f"frame {i} differs in {np.count_nonzero(replay[i] != f)} values"
    # and the poses really change over the clip
    assert np.abs(replay[0].astype(int) - replay[-1].astype(int)).mean() > 1.0


def test_clip_h264_one_frame_per_step(tmp_path: Path, scene: mujoco.MjModel, trajectory: tuple) -> None:
    qpos, sim_frames = trajectory
    out = tmp_path / "clip.mp4"
    info = render_clip(scene, qpos, out, config=SMALL, camera=CameraPreset(fit="model"))
    assert info.path == str(out) and out.exists()
    assert (info.codec, info.container, info.num_frames, info.fps) == ("h264", "mp4", 40, 30)
    assert info.duration_s == pytest.approx(40 / 30)
    assert info.backend == gl_mod.active_backend()
    back = probe_clip(out)
    assert back["codec"] == "h264" and back["pix_fmt"] == "yuv420p"
    assert (back["width"], back["height"], back["frames"]) == (320, 240, 40)
    assert back["fps"] == pytest.approx(30.0)
    assert back["duration_s"] == pytest.approx(40 / 30, abs=0.04)
    data = out.read_bytes()
    assert data.index(b"moov") < data.index(b"mdat"), "+faststart: the index must precede the media"
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"
    # the decoded video is the replayed frames up to lossy coding: PSNR > 30 dB per frame
    with av.open(str(out)) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    for i in (0, 20, 39):
        mse = np.mean((decoded[i].astype(np.float64) - sim_frames[i].astype(np.float64)) ** 2)
        assert 10 * math.log10(255**2 / max(mse, 1e-9)) > 30.0
    # poster: a JPEG of the first frame, same size
    assert info.poster_path == str(tmp_path / "clip.jpg")
    poster = Path(info.poster_path)
    assert poster.read_bytes()[:2] == b"\xff\xd8"
    with av.open(str(poster)) as c:
        img = next(c.decode(video=0)).to_ndarray(format="rgb24")
    assert img.shape == (240, 320, 3)
    assert np.abs(img.astype(int) - decoded[0].astype(int)).mean() < 4.0


def test_clip_vp9_webm_fps_and_png_poster(tmp_path: Path, scene: mujoco.MjModel, trajectory: tuple) -> None:
    qpos, _ = trajectory
    video = VideoConfig(fps=20, poster="png", poster_frame=1.0)
    info = render_clip(scene, qpos[:25], tmp_path / "clip.webm", config=SMALL, video=video)
    back = probe_clip(info.path)
    assert (info.codec, info.container) == ("vp9", "webm")
    assert back["codec"] == "vp9" and back["pix_fmt"] == "yuv420p" and back["frames"] == 25
    assert back["fps"] == pytest.approx(20.0)
    assert info.duration_s == pytest.approx(25 / 20)
    assert back["duration_s"] == pytest.approx(25 / 20, abs=0.06)
    assert Path(info.poster_path or "").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_explicit_codec_and_encode_frames(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    frames = np.repeat(rng.integers(0, 255, size=(1, 64, 96, 3), dtype=np.uint8), 12, axis=0)
    frames[6:] //= 2
    info = encode_frames(frames, tmp_path / "x.mkv", VideoConfig(codec="vp9", poster="none"))
    assert info.poster_path is None and probe_clip(info.path)["frames"] == 12
    info = encode_frames(frames, tmp_path / "x.mp4", VideoConfig(fps=60))
    back = probe_clip(info.path)
    assert (back["codec"], back["frames"], back["fps"]) == ("h264", 12, 60.0)


def test_writer_errors_leave_no_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="even"):
        VideoWriter(tmp_path / "odd.mp4", 65, 48)
    w = VideoWriter(tmp_path / "empty.mp4", 64, 48)
    with pytest.raises(ValueError, match="no frames"):
        w.close()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="frame must be"), VideoWriter(tmp_path / "bad.mp4", 64, 48) as w2:
        w2.write(np.zeros((48, 64, 3), np.uint8))
        w2.write(np.zeros((10, 10, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="even"):
        RenderConfig(width=321, height=240)


def test_overlay_only_touches_the_corner_and_bar(scene: mujoco.MjModel) -> None:
    q = np.repeat(rest_pose(scene)[None], 4, axis=0)
    cam = fit_camera(scene, CameraPreset(), rest_pose(scene), aspect=320 / 240)
    plain = render_frames(scene, q, camera=cam, config=SMALL)
    both = render_frames(scene, q, camera=cam, config=RenderConfig(width=320, height=240, overlay="both"))
    assert np.array_equal(plain[0], plain[3])  # same pose, same frame
    diff = np.any(both != plain, axis=-1)  # [4, h, w]
    rows, cols = np.nonzero(diff.any(axis=0))
    bar_rows = max(4, 240 // 80)
    in_bar = rows >= 240 - bar_rows
    in_counter = (rows < 40) & (cols > 320 - 90)
    assert np.all(in_bar | in_counter), "overlay drew outside the bar and the top-right counter"
    # the bar grows: frame 1/4 covers ~a quarter of the width, 4/4 all of it
    amber = np.all(np.abs(both[:, 239].astype(int) - (242, 191, 25)) < 12, axis=-1)  # [4, w]
    assert amber[0].mean() == pytest.approx(0.25, abs=0.02) and amber[3].mean() == pytest.approx(
        1.0, abs=0.01
    )
    assert np.all(both[0, 239, -10:] < 40)  # the rest of the bar is the dark track
    assert diff[:, :40, 230:].any()  # the counter text is there


def test_render_frames_matches_render_qpos(scene: mujoco.MjModel, trajectory: tuple) -> None:
    qpos, sim_frames = trajectory
    cam = fit_camera(scene, CameraPreset(), rest_pose(scene), aspect=320 / 240)
    frames = render_frames(scene, qpos[:3], camera=cam, config=SMALL)
    assert np.array_equal(frames, np.stack(sim_frames[:3]))


def test_no_backend_error_names_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gl_mod, "_active", None)
    monkeypatch.setattr(gl_mod, "_probe_cache", {"egl": "EGLError: no display", "osmesa": "no lib"})
    monkeypatch.setattr(gl_mod, "_has_lib", lambda so: so not in ("libEGL_mesa.so.0", "libOSMesa.so.8"))
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    with pytest.raises(RenderBackendError) as err:
        select_backend()
    msg = str(err.value)
    assert "egl: EGLError: no display" in msg and "osmesa: no lib" in msg
    assert "libegl-mesa0" in msg and "libosmesa6" in msg and "apt-get install" in msg
    with pytest.raises(RenderBackendError, match="needs a display"):
        select_backend("glfw")


@pytest.mark.skipif(not HAS_REGISTRY, reason=REGISTRY_REASON)
def test_every_task_fits_in_view() -> None:
    tasks = list(sim.list_tasks())
    assert tasks
    for task in tasks:
        model = sim.build_model(task)
        geoms = moving_geoms(model)
        assert len(geoms), task
        q = rest_pose(model)
        cam = fit_camera(model, camera_for_task(task), q)
        d = mujoco.MjData(model)
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_camlight(model, d)
        xy = _project(model, d, cam.to_mjv(), 4 / 3, np.array(d.geom_xpos[geoms]))
        assert np.all(np.abs(xy) < 1.0), f"{task}: max |ndc| {np.abs(xy).max():.3f}"
        assert np.abs(xy).max() > 0.5, f"{task}: the fit is far too loose"


@pytest.mark.skipif(not (HAS_REGISTRY and hasattr(sim, "make")), reason=REGISTRY_REASON)
@pytest.mark.parametrize("task", ["HandOver", "CatchUnderarm"])
def test_replay_of_env_qpos_equals_env_frames(task: str) -> None:
    """The simulator's frame of each step -- its full physics state (time, qpos, qvel, act, warmstart...)
    loaded into an MjData with mj_setState + mj_forward -- equals the frame replayed from info["qpos"]."""
    if task not in sim.list_tasks():
        pytest.skip(f"{task} is not registered")
    from sim.rollout import smooth_policy

    env = sim.make(task, num_envs=1, seed=5, nthread=1, autoreset=False)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(env.model)
    try:
        plan = smooth_policy(env.act_dim, 12, seed=5)
        live: list[np.ndarray] = []
        stored: list[np.ndarray] = []
        with Renderer(env.model, SMALL, camera_for_task(task)) as r:
            r.fit(np.array(env.state.qpos[0]))
            for t in range(len(plan)):
                _, _, done, info = env.step(plan[t][None])
                states = getattr(env, "_states", None)  # the batch of full physics states, if exposed
                if states is not None and states.shape[1] == mujoco.mj_stateSize(env.model, full):
                    mujoco.mj_setState(env.model, d, states[0], full)
                else:
                    d.qpos[:] = info["qpos"][0]
                    d.qvel[:] = info["qvel"][0]
                mujoco.mj_forward(env.model, d)
                live.append(r.render_data(d))
                stored.append(info["qpos"][0])
                if done[0]:
                    break
            replay = r.render_sequence(np.array(stored))
    finally:
        env.close()
    assert replay is not None and len(replay) == len(live) >= 5
    for i, f in enumerate(live):
        assert np.array_equal(replay[i], f), (
            f"{task} step {i}: {np.count_nonzero(replay[i] != f)} values differ"
        )
    assert not np.array_equal(replay[0], replay[-1])  # the hands moved


@pytest.mark.skipif(not HAS_REGISTRY, reason=REGISTRY_REASON)
def test_render_npz_of_a_scripted_rollout(tmp_path: Path) -> None:
    from sim.rollout import scripted_rollout
    from sim.video import render_npz

    task = "HandOver" if "HandOver" in sim.list_tasks() else sim.list_tasks()[0]
    ro = scripted_rollout(task, seed=1, max_steps=20)
    npz = tmp_path / "traj.npz"
    np.savez(npz, qpos=ro["qpos"], task=np.array(task))
    seen: list[tuple[int, int]] = []
    info = render_npz(npz, config=SMALL, progress=lambda i, n: seen.append((i, n)))
    h = len(ro["qpos"])
    assert info.path == str(tmp_path / "traj.mp4") and info.extra["task"] == task
    assert probe_clip(info.path)["frames"] == h == info.num_frames
    assert seen[0] == (1, h) and seen[-1] == (h, h) and len(seen) == h


def test_encoder_failure_is_raised_and_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sim.encoding as encoding_mod

    real = encoding_mod.av.VideoFrame.from_numpy_buffer
    calls = {"n": 0}

    def flaky(arr: np.ndarray, format: str) -> av.VideoFrame:  # noqa: A002 - PyAV's keyword
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk on fire")
        return real(arr, format=format)

    monkeypatch.setattr(encoding_mod.av.VideoFrame, "from_numpy_buffer", flaky, raising=True)
    frames = np.zeros((40, 48, 64, 3), np.uint8)  # more frames than the queue holds
    with pytest.raises(RuntimeError, match="disk on fire"):
        encode_frames(frames, tmp_path / "x.mp4", VideoConfig(queue_size=2))
    assert list(tmp_path.iterdir()) == []
