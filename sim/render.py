"""Headless MuJoCo rendering of stored ``qpos``: :class:`Renderer`, one off-screen renderer per thread.

The GL backend (EGL first, OSMesa as the fallback, ``MUJOCO_GL``) is chosen in :mod:`sim.gl`; the renderer
creates that backend's GL context itself, so it does not depend on what ``import mujoco`` picked.

Replay (:class:`Renderer.render_qpos`): the frame is a pure function of the pose, computed with
``mj_kinematics`` + ``mj_camlight`` (+ ``mj_tendon`` when tendons are shown), so rendering a stored ``qpos``
gives the same pixels as rendering the live ``MjData`` of the simulator at that step (after its
``mj_forward``/``mj_kinematics``); the tests check pixel equality.  Nothing is re-simulated.
"""

from __future__ import annotations

import contextlib
import threading
import weakref
from collections.abc import Callable
from typing import Any, TypeAlias

import mujoco
import numpy as np

from sim.cameras import CameraPreset, FittedCamera, RenderConfig, fit_camera
from sim.gl import GLBackend, context_class, select_backend

__all__ = ["Renderer", "reference_scene", "render_frames"]

_bound = threading.local()
"""``_bound.renderer``: a weak reference to the Renderer whose GL context is current on this
thread. Several renderers may live on one thread (one per Gymnasium env of a vector of them); each
binds its own context before it draws, else it would draw into whichever was made current last."""


def _is_bound(renderer: Renderer) -> bool:
    ref = getattr(_bound, "renderer", None)
    return ref is not None and ref() is renderer


def reference_scene() -> mujoco.MjModel:
    """Two OpenAI Shadow Hands (the second turned 180 degrees about z) and a free egg, composed from the
    gymnasium-robotics MJCF with ``MjSpec``.  For tests and benchmarks that must not depend on the task
    registry; the tasks build their own scenes (``sim.build_model``)."""
    from importlib import resources

    root = resources.files("gymnasium_robotics") / "envs" / "assets" / "hand"
    path = str(root / "manipulate_egg.xml")
    spec = mujoco.MjSpec.from_file(path)
    spec.delete(spec.body("target"))
    other = mujoco.MjSpec.from_file(path)
    frame = spec.worldbody.add_frame()
    frame.pos = [2.0, 1.34, 0.0]  # mirror of the first hand's mount across (1, 0.67); palms 0.4 m apart
    frame.quat = [0.0, 0.0, 0.0, 1.0]
    frame.attach_body(other.body("robot0:hand mount"), "rh1_", "")
    egg = spec.body("object")
    egg.pos = [1.0, 0.67, 0.2]
    return spec.compile()


CameraLike: TypeAlias = CameraPreset | FittedCamera | mujoco.MjvCamera | str | int | None


class Renderer:
    """Off-screen renderer of one model with one camera, on the calling thread's GL context.

    ``camera``: a :class:`CameraPreset` (fitted on :meth:`fit` or on the first frame rendered), a
    :class:`FittedCamera`, an ``MjvCamera``, a model camera name/id, or None (the fitted default).
    The renderer works on a private copy of ``model`` (offscreen buffer size, headlight); the copy has the
    same kinematics, so ``MjData`` of the original model can be rendered.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        config: RenderConfig | None = None,
        camera: CameraLike = None,
        *,
        backend: str | None = None,
        max_geom: int = 10000,
    ) -> None:
        self._gl: Any = None
        self._con: mujoco.MjrContext | None = None
        self.config = config or RenderConfig()
        self.backend: GLBackend = select_backend(backend)
        cfg = self.config
        m = _copy_model(model)
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), cfg.width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), cfg.height)
        m.vis.quality.offsamples = cfg.msaa_samples
        m.vis.quality.shadowsize = cfg.shadow_size
        if cfg.fovy is not None:
            m.vis.global_.fovy = cfg.fovy
        m.vis.headlight.active = 1
        m.vis.headlight.ambient[:] = cfg.headlight_ambient
        m.vis.headlight.diffuse[:] = cfg.headlight_diffuse
        m.vis.headlight.specular[:] = cfg.headlight_specular
        if not cfg.model_lights:
            m.light_active[:] = 0
        self.model = m
        self.data = mujoco.MjData(m)
        self._thread = threading.get_ident()
        self._gl = context_class(self.backend)(m.vis.global_.offwidth, m.vis.global_.offheight)
        self._gl.make_current()
        _bound.renderer = weakref.ref(self)
        self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(m, maxgeom=max_geom)
        self._opt = mujoco.MjvOption()
        self._opt.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = cfg.show_tendons
        self._rect = mujoco.MjrRect(0, 0, cfg.width, cfg.height)
        self._pert = mujoco.MjvPerturb()
        self._cam: mujoco.MjvCamera | None = None
        self._preset: CameraPreset | None = None
        self.fitted: FittedCamera | None = None
        self.set_camera(camera)

    # -- camera -------------------------------------------------------------------------------------
    def set_camera(self, camera: CameraLike) -> None:
        self._preset = None
        self.fitted = None
        if camera is None:
            camera = CameraPreset()
        if isinstance(camera, CameraPreset):
            self._preset = camera
            self._cam = None
        elif isinstance(camera, FittedCamera):
            self.fitted = camera
            self._cam = camera.to_mjv()
        elif isinstance(camera, mujoco.MjvCamera):
            self._cam = camera
        else:
            cam_id = camera
            if isinstance(camera, str):
                cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
                if cam_id < 0:
                    raise ValueError(f"the model has no camera named {camera!r}")
            if not 0 <= int(cam_id) < self.model.ncam:
                raise ValueError(f"camera id {cam_id} out of range [0, {self.model.ncam})")
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = int(cam_id)
            self._cam = cam

    def fit(
        self,
        qpos: np.ndarray | None = None,
        *,
        mocap_pos: np.ndarray | None = None,
        mocap_quat: np.ndarray | None = None,
    ) -> FittedCamera | None:
        """Fit a preset camera to ``qpos`` (``[nq]`` or ``[H, nq]``); a no-op for explicit cameras."""
        if self._preset is None:
            return self.fitted
        self.fitted = fit_camera(
            self.model,
            self._preset,
            qpos,
            aspect=self.config.width / self.config.height,
            mocap_pos=mocap_pos,
            mocap_quat=mocap_quat,
        )
        self._cam = self.fitted.to_mjv()
        return self.fitted

    # -- rendering ----------------------------------------------------------------------------------
    def _check_thread(self) -> None:
        if threading.get_ident() != self._thread:
            # a GL context is current on one thread at a time; EGL refuses to bind a context that is
            # still current on the thread that created it
            try:
                self._gl.make_current()
            except Exception as exc:
                raise RuntimeError(
                    "a Renderer must be used on the thread that created it (its GL context is bound there); "
                    "create one Renderer per thread"
                ) from exc
            self._thread = threading.get_ident()
            _bound.renderer = weakref.ref(self)
        elif not _is_bound(self):
            self._gl.make_current()
            _bound.renderer = weakref.ref(self)

    def _draw(self, data: mujoco.MjData, frame: int | None, total: int | None) -> None:
        if self._con is None:
            raise RuntimeError("renderer is closed")
        self._check_thread()
        if self._cam is None:
            self.fit(np.array(data.qpos))
        assert self._cam is not None
        scn = self._scene
        mujoco.mjv_updateScene(
            self.model, data, self._opt, self._pert, self._cam, mujoco.mjtCatBit.mjCAT_ALL, scn
        )
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
        scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.config.reflections
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = self.config.skybox
        mujoco.mjr_render(self._rect, scn, self._con)
        ov = self.config.overlay
        if frame is not None and ov != "none":
            self._overlay(frame, total, ov)

    def _overlay(self, frame: int, total: int | None, ov: str) -> None:
        assert self._con is not None
        w, h = self.config.width, self.config.height
        if ov in ("bar", "both") and total:
            bh = max(4, h // 80)
            frac = (frame + 1) / total
            mujoco.mjr_rectangle(mujoco.MjrRect(0, 0, w, bh), 0.1, 0.1, 0.1, 1.0)
            mujoco.mjr_rectangle(mujoco.MjrRect(0, 0, max(1, round(w * frac)), bh), 0.95, 0.75, 0.1, 1.0)
        if ov in ("counter", "both"):
            text = f"{frame + 1}/{total}" if total else f"{frame + 1}"
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPRIGHT,
                self._rect,
                text,
                "",
                self._con,
            )

    def render_raw(
        self,
        data: mujoco.MjData,
        out: np.ndarray | None = None,
        *,
        frame: int | None = None,
        total: int | None = None,
    ) -> np.ndarray:
        """Render ``data`` (kinematics already computed) into ``out`` **bottom row first** (OpenGL
        order; :meth:`render_data` flips).  The video pipeline flips on its encoder thread instead."""
        cfg = self.config
        if out is None:
            out = np.empty((cfg.height, cfg.width, 3), dtype=np.uint8)
        self._draw(data, frame, total)
        mujoco.mjr_readPixels(out, None, self._rect, self._con)
        return out

    def render_data(
        self, data: mujoco.MjData, *, frame: int | None = None, total: int | None = None
    ) -> np.ndarray:
        """RGB ``[height, width, 3]`` uint8, top row first, of a live ``MjData`` as it is."""
        return np.ascontiguousarray(self.render_raw(data, frame=frame, total=total)[::-1])

    def set_pose(
        self, qpos: np.ndarray, mocap_pos: np.ndarray | None = None, mocap_quat: np.ndarray | None = None
    ) -> mujoco.MjData:
        """Put ``qpos`` (and mocap poses) into the renderer's own ``MjData`` and compute what drawing
        needs: body/geom poses, cameras and lights, and tendon paths when tendons are shown."""
        d = self.data
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (self.model.nq,):
            raise ValueError(f"qpos must have shape ({self.model.nq},), got {q.shape}")
        d.qpos[:] = q
        if mocap_pos is not None:
            d.mocap_pos[:] = mocap_pos
        if mocap_quat is not None:
            d.mocap_quat[:] = mocap_quat
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_camlight(self.model, d)
        if self.config.show_tendons and self.model.ntendon:
            mujoco.mj_tendon(self.model, d)
        return d

    def render_qpos(
        self,
        qpos: np.ndarray,
        *,
        mocap_pos: np.ndarray | None = None,
        mocap_quat: np.ndarray | None = None,
        frame: int | None = None,
        total: int | None = None,
    ) -> np.ndarray:
        """RGB frame (top row first) of one stored pose; pixel-equal to :meth:`render_data` of a
        simulator ``MjData`` in that pose."""
        return self.render_data(self.set_pose(qpos, mocap_pos, mocap_quat), frame=frame, total=total)

    def render_sequence(
        self,
        qpos: np.ndarray,
        *,
        mocap_pos: np.ndarray | None = None,
        mocap_quat: np.ndarray | None = None,
        sink: Callable[[int, np.ndarray], None] | None = None,
        raw: bool = False,
    ) -> np.ndarray | None:
        """Render every row of ``qpos [H, nq]`` (one frame per stored control step).

        Without ``sink`` returns ``[H, height, width, 3]`` (top row first).  With ``sink`` each frame is
        handed to ``sink(i, frame)`` as soon as it is read back (a fresh array; bottom row first if
        ``raw``) and None is returned: that is how the video pipeline overlaps rendering and encoding.
        """
        seq = np.asarray(qpos, dtype=np.float64)
        if seq.ndim != 2 or seq.shape[1] != self.model.nq:
            raise ValueError(f"qpos must be [H, {self.model.nq}], got {seq.shape}")
        n = len(seq)
        if self._cam is None:
            self.fit(seq, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
        out: np.ndarray | None = None
        if sink is None:
            out = np.empty((n, self.config.height, self.config.width, 3), dtype=np.uint8)
        mp = None if mocap_pos is None else np.asarray(mocap_pos)
        mq = None if mocap_quat is None else np.asarray(mocap_quat)
        for i in range(n):
            d = self.set_pose(seq[i], None if mp is None else mp[i], None if mq is None else mq[i])
            if sink is None:
                assert out is not None
                self.render_raw(d, out[i], frame=i, total=n)
                out[i] = out[i][::-1]
            else:
                buf = self.render_raw(d, frame=i, total=n)
                sink(i, buf if raw else np.ascontiguousarray(buf[::-1]))
        return out

    # -- lifetime -----------------------------------------------------------------------------------
    def close(self) -> None:
        if self._con is not None:
            with contextlib.suppress(Exception):
                self._gl.make_current()
            _bound.renderer = None  # this context was made current to be freed; no renderer is bound
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


def render_frames(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    *,
    camera: CameraLike = None,
    config: RenderConfig | None = None,
    mocap_pos: np.ndarray | None = None,
    mocap_quat: np.ndarray | None = None,
) -> np.ndarray:
    """Frames ``[H, height, width, 3]`` uint8 (top row first) of ``qpos [H, nq]``, no encoding."""
    with Renderer(model, config, camera) as r:
        out = r.render_sequence(
            np.asarray(qpos, dtype=np.float64), mocap_pos=mocap_pos, mocap_quat=mocap_quat
        )
    assert out is not None
    return out


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.deepcopy(model)
