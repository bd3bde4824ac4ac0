"""Headless MuJoCo rendering: EGL first, OSMesa as the fallback, and replay of stored ``qpos``.

Backend choice (:func:`select_backend`)
    * ``MUJOCO_GL=egl`` or ``MUJOCO_GL=osmesa`` in the environment: that backend, no fallback; if it
      cannot create a context the error names the Debian packages that are missing.
    * ``MUJOCO_GL`` unset (or empty): EGL is tried, then OSMesa, each in a short subprocess (PyOpenGL binds
      its platform once per process, so a failed EGL attempt in-process would rule out OSMesa).  The
      winner is written to ``os.environ["MUJOCO_GL"]`` (children inherit it and skip the probe) and logged.
    * Any other value (``glfw``, ``glx``) is refused: those need a display.

    Debian packages: EGL needs ``libegl1 libegl-mesa0 libgl1-mesa-dri`` (Mesa llvmpipe on the CPU; on a
    GPU machine the vendor's EGL is used instead); OSMesa needs ``libosmesa6``.

MuJoCo reads ``MUJOCO_GL`` when ``import mujoco`` runs, which in a real program has usually happened
before anybody asks for a renderer.  This module therefore never relies on that import-time choice: it
creates the chosen backend's GL context itself (``mujoco.egl.GLContext`` or ``mujoco.osmesa.GLContext``),
and :func:`install_backend` also points ``mujoco.Renderer`` at it, so code that uses ``mujoco.Renderer``
directly gets the same headless backend.

Replay (:class:`Renderer.render_qpos`): the frame is a pure function of the pose, computed with
``mj_kinematics`` + ``mj_camlight`` (+ ``mj_tendon`` when tendons are shown), so rendering a stored ``qpos``
gives the same pixels as rendering the live ``MjData`` of the simulator at that step (after its
``mj_forward``/``mj_kinematics``); the tests check pixel equality.  Nothing is re-simulated.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import logging
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import Any, Literal, TypeAlias, cast

import mujoco
import numpy as np

from sim.cameras import CameraPreset, FittedCamera, RenderConfig, fit_camera

__all__ = [
    "BACKENDS",
    "DEBIAN_PACKAGES",
    "GLBackend",
    "RenderBackendError",
    "Renderer",
    "active_backend",
    "install_backend",
    "missing_packages",
    "probe_backend",
    "reference_scene",
    "select_backend",
]

log = logging.getLogger(__name__)

GLBackend = Literal["egl", "osmesa"]
BACKENDS: tuple[GLBackend, ...] = ("egl", "osmesa")
DEBIAN_PACKAGES: dict[str, tuple[str, ...]] = {
    "egl": ("libegl1", "libegl-mesa0", "libgl1-mesa-dri"),
    "osmesa": ("libosmesa6",),
}
# (shared object, Debian package that ships it); the DRI entry is a glob over the multiarch dirs
_LIBS: dict[str, tuple[tuple[str, str], ...]] = {
    "egl": (
        ("libEGL.so.1", "libegl1"),
        ("libEGL_mesa.so.0", "libegl-mesa0"),
        ("dri:swrast", "libgl1-mesa-dri"),
    ),
    "osmesa": (("libOSMesa.so.8", "libosmesa6"),),
}

_lock = threading.Lock()
_active: GLBackend | None = None
_probe_cache: dict[str, str | None] = {}


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend could be used; the message says which Debian packages to install."""


def _has_lib(soname: str) -> bool:
    if soname.startswith("dri:"):
        pats = [
            "/usr/lib/*/dri/*swrast_dri.so",
            "/usr/lib/dri/*swrast_dri.so",
            "/usr/lib64/dri/*swrast_dri.so",
        ]
        return any(glob.glob(p) for p in pats)
    try:
        ctypes.CDLL(soname)
    except OSError:
        return False
    return True


def missing_packages(backend: str) -> list[str]:
    """The Debian packages of ``backend`` whose libraries cannot be loaded (empty when all are there)."""
    if backend not in _LIBS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    return [pkg for soname, pkg in _LIBS[backend] if not _has_lib(soname)]


def _hint(backend: str) -> str:
    missing = missing_packages(backend)
    if missing:
        return f"missing Debian package(s): {' '.join(missing)} (apt-get install -y {' '.join(missing)})"
    return (
        f"its Debian packages are installed ({' '.join(DEBIAN_PACKAGES[backend])}) but no context could be "
        "created (a GPU machine needs the vendor's EGL driver; elsewhere Mesa's llvmpipe is used)"
    )


_PROBE_CODE = r"""
import os, sys
import mujoco
be = os.environ["MUJOCO_GL"]
mod = __import__("mujoco." + be, fromlist=["GLContext"])
ctx = mod.GLContext(64, 64)
ctx.make_current()
m = mujoco.MjModel.from_xml_string(
    '<mujoco><visual><global offwidth="64" offheight="64"/></visual><worldbody>'
    '<light pos="0 0 2"/><geom type="box" size=".3 .3 .3" rgba="1 0 0 1"/></worldbody></mujoco>')
d = mujoco.MjData(m); mujoco.mj_forward(m, d)
scn = mujoco.MjvScene(m, 100); cam = mujoco.MjvCamera(); mujoco.mjv_defaultFreeCamera(m, cam)
mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
con = mujoco.MjrContext(m, 150); mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
import numpy as np
rect = mujoco.MjrRect(0, 0, 64, 64); px = np.zeros((64, 64, 3), np.uint8)
mujoco.mjr_render(rect, scn, con); mujoco.mjr_readPixels(px, None, rect, con)
assert px[..., 0].max() > 100, "blank frame"
print("ok", mod.__name__)
"""


def probe_backend(backend: str, timeout: float = 60.0) -> str | None:
    """Try ``backend`` in a fresh Python process (renders one frame of a box).  ``None`` when it works,
    else the reason (last line of the child's error).  Results are cached per process."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    if backend in _probe_cache:
        return _probe_cache[backend]
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        res = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE], env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        reason: str | None = f"probe timed out after {timeout:.0f}s"
    else:
        if res.returncode == 0 and "ok" in res.stdout:
            reason = None
        else:
            lines = [ln for ln in (res.stderr or res.stdout).strip().splitlines() if ln.strip()]
            reason = lines[-1] if lines else f"probe exited with {res.returncode}"
    _probe_cache[backend] = reason
    return reason


def active_backend() -> GLBackend | None:
    """The backend this process has committed to, or None before the first renderer."""
    return _active


def select_backend(prefer: str | None = None) -> GLBackend:
    """Pick the GL backend for this process (see the module docstring) and return its name.

    ``prefer`` (``"egl"``/``"osmesa"``) acts like ``MUJOCO_GL``.  Raises :class:`RenderBackendError`
    naming the missing Debian packages when nothing works.  Once a backend is active it is returned as
    is: one process renders with one backend (PyOpenGL binds its platform on first import).
    """
    global _active
    with _lock:
        if _active is not None:
            if prefer is not None and prefer != _active:
                raise RenderBackendError(
                    f"this process already renders with {_active!r}; {prefer!r} needs a new process "
                    "(PyOpenGL binds one platform per process)"
                )
            return _active
        requested = (prefer if prefer is not None else os.environ.get("MUJOCO_GL", "")).strip().lower()
        pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        if requested in ("", "auto"):
            if pyopengl in BACKENDS and "OpenGL" in sys.modules:
                candidates: tuple[GLBackend, ...] = (cast(GLBackend, pyopengl),)
            else:
                candidates = BACKENDS
            explicit = False
        elif requested in BACKENDS:
            candidates = (cast(GLBackend, requested),)
            explicit = True
        else:
            raise RenderBackendError(
                f"MUJOCO_GL={requested!r} needs a display; headless rendering supports 'egl' "
                "(Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) or 'osmesa' (Debian: libosmesa6), "
                "or leave MUJOCO_GL unset to pick automatically"
            )
        if pyopengl and pyopengl not in candidates and "OpenGL" in sys.modules:
            raise RenderBackendError(
                f"PyOpenGL is already bound to PYOPENGL_PLATFORM={pyopengl!r} in this process; "
                f"{candidates[0]!r} needs a new process"
            )
        errors: list[str] = []
        for be in candidates:
            if explicit or len(candidates) == 1:
                err = _try_in_process(be)
            else:
                err = probe_backend(be)
                if err is None:
                    err = _try_in_process(be)
            if err is None:
                _active = be
                os.environ["MUJOCO_GL"] = be
                log.info("sim.render: using MUJOCO_GL=%s", be)
                return be
            errors.append(f"{be}: {err}; {_hint(be)}")
        msg = "no headless OpenGL backend works. " + " | ".join(errors)
        if explicit:
            other = [b for b in BACKENDS if b != candidates[0]]
            msg += (
                f" (MUJOCO_GL={candidates[0]} was asked for explicitly, so {other[0]} was not tried; "
                f"unset MUJOCO_GL to fall back automatically)"
            )
        raise RenderBackendError(msg)


def _context_class(backend: GLBackend) -> type[Any]:
    if "OpenGL" not in sys.modules:  # PyOpenGL reads its platform once, on first import
        os.environ["PYOPENGL_PLATFORM"] = backend
    if backend == "egl":
        from mujoco import egl as mod
    else:
        from mujoco import osmesa as mod
    return cast(type[Any], mod.GLContext)


def _try_in_process(backend: GLBackend) -> str | None:
    try:
        cls = _context_class(backend)
        ctx = cls(16, 16)
        ctx.make_current()
        ctx.free()
    except Exception as exc:  # noqa: BLE001 - any failure means "this backend is unusable"
        return f"{type(exc).__name__}: {exc}".strip()
    return None


def install_backend(prefer: str | None = None) -> GLBackend:
    """:func:`select_backend`, then make ``mujoco.Renderer`` (and ``mujoco.GLContext``) use that
    backend even if ``mujoco`` was imported before ``MUJOCO_GL`` was set."""
    be = select_backend(prefer)
    cls = _context_class(be)
    from mujoco.rendering.classic import gl_context

    gl_context.GLContext = cls
    mujoco.GLContext = cls
    return be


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
        self._gl = _context_class(self.backend)(m.vis.global_.offwidth, m.vis.global_.offheight)
        self._gl.make_current()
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


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.deepcopy(model)
