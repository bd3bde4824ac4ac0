"""The headless OpenGL backend of this process: EGL first, OSMesa as the fallback.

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
before anybody asks for a renderer.  This module therefore never relies on that import-time choice:
:func:`context_class` gives the chosen backend's GL context class (``mujoco.egl.GLContext`` or
``mujoco.osmesa.GLContext``), which :class:`sim.render.Renderer` creates itself, and
:func:`install_backend` also points ``mujoco.Renderer`` at it, so code that uses ``mujoco.Renderer``
directly gets the same headless backend.
"""

from __future__ import annotations

import ctypes
import glob
import logging
import os
import subprocess
import sys
import threading
from typing import Any, Literal, cast

import mujoco

__all__ = [
    "BACKENDS",
    "DEBIAN_PACKAGES",
    "GLBackend",
    "RenderBackendError",
    "active_backend",
    "context_class",
    "install_backend",
    "missing_packages",
    "probe_backend",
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
                log.info("sim.gl: using MUJOCO_GL=%s", be)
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


def context_class(backend: GLBackend) -> type[Any]:
    """The GL context class of ``backend`` (``mujoco.egl.GLContext`` or ``mujoco.osmesa.GLContext``)."""
    if "OpenGL" not in sys.modules:  # PyOpenGL reads its platform once, on first import
        os.environ["PYOPENGL_PLATFORM"] = backend
    if backend == "egl":
        from mujoco import egl as mod
    else:
        from mujoco import osmesa as mod
    return cast(type[Any], mod.GLContext)


def _try_in_process(backend: GLBackend) -> str | None:
    try:
        cls = context_class(backend)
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
    cls = context_class(be)
    from mujoco.rendering.classic import gl_context

    gl_context.GLContext = cls
    mujoco.GLContext = cls
    return be
