"""EGL and OSMesa, each in its own process (MuJoCo and PyOpenGL bind one GL platform per process).

Each child renders the reference two-hand scene and, when the task registry exists, every registered
task, and reports how many pixels differ from the background (the same camera with all geoms hidden).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import sim

HAS_REGISTRY = hasattr(sim, "list_tasks") and hasattr(sim, "build_model")
REGISTRY_REASON = (
    "sim.list_tasks/sim.build_model are not in this checkout yet (the task registry is built separately)"
)
ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import hashlib, json, os, sys
import numpy as np
import sim
from sim.cameras import RenderConfig, camera_for_task, rest_pose
from sim.gl import active_backend, select_backend
from sim.render import Renderer, reference_scene

backend = select_backend()
scenes = [("reference", reference_scene())]
registry = hasattr(sim, "list_tasks") and hasattr(sim, "build_model")
if registry and not os.environ.get("RENDER_TEST_ONLY_REFERENCE"):
    scenes += [(t, sim.build_model(t)) for t in sim.list_tasks()]
out = {"backend": backend, "active": active_backend(), "registry": registry, "frames": {}}
cfg = RenderConfig(width=320, height=240)
for name, m in scenes:
    with Renderer(m, cfg, camera_for_task(name)) as r:
        q = rest_pose(m)
        img = r.render_qpos(q)
        r._opt.geomgroup[:] = 0
        bg = r.render_qpos(q)
    out["frames"][name] = {
        "differ": float(np.any(img != bg, axis=-1).mean()),
        "colors": int(len(np.unique(img.reshape(-1, 3), axis=0))),
        "sha1": hashlib.sha1(img.tobytes()).hexdigest(),
        "mean": float(img.mean()),
    }
print("RESULT " + json.dumps(out))
"""


def _start(env_extra: dict[str, str]) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(env_extra)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen(
        [sys.executable, "-c", CHILD],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _result(proc: subprocess.Popen[str]) -> dict[str, Any]:
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    line = next(ln for ln in out.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def _run(env_extra: dict[str, str]) -> dict[str, Any]:
    return _result(_start(env_extra))


@pytest.fixture(scope="module")
def results() -> dict[str, dict[str, Any]]:
    procs = {be: _start({"MUJOCO_GL": be}) for be in ("egl", "osmesa")}  # in parallel
    return {be: _result(p) for be, p in procs.items()}


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_backend_renders_non_blank_frame(results: dict[str, dict[str, Any]], backend: str) -> None:
    r = results[backend]
    assert r["backend"] == backend and r["active"] == backend
    for name, f in r["frames"].items():
        assert f["differ"] > 0.03, (
            f"{backend} {name}: only {f['differ']:.1%} of pixels differ from background"
        )
        assert f["colors"] > 50, f"{backend} {name}: {f['colors']} colours"
    assert "reference" in r["frames"]


@pytest.mark.skipif(not HAS_REGISTRY, reason=REGISTRY_REASON)
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_backend_renders_every_registered_task(results: dict[str, dict[str, Any]], backend: str) -> None:
    import sim

    r = results[backend]
    assert r["registry"]
    tasks = list(sim.list_tasks())
    assert tasks and set(r["frames"]) == {"reference", *tasks}
    for task in tasks:
        f = r["frames"][task]
        assert f["differ"] > 0.03 and f["colors"] > 50, (backend, task, f)


def test_egl_and_osmesa_agree(results: dict[str, dict[str, Any]]) -> None:
    # both are Mesa's llvmpipe here: the pictures are the same up to rasteriser rounding
    for name, f in results["egl"]["frames"].items():
        g = results["osmesa"]["frames"][name]
        assert abs(f["mean"] - g["mean"]) < 1.0, name
        assert abs(f["differ"] - g["differ"]) < 0.01, name


def test_auto_picks_egl_first() -> None:
    r = _run({"RENDER_TEST_ONLY_REFERENCE": "1"})
    assert r["backend"] == "egl"


def test_auto_falls_back_to_osmesa_when_egl_is_broken() -> None:
    # glvnd finds no EGL vendor library: a real EGL failure, not a mock
    r = _run(
        {"__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/egl_vendor.json", "RENDER_TEST_ONLY_REFERENCE": "1"}
    )
    assert r["backend"] == "osmesa"
    assert r["frames"]["reference"]["differ"] > 0.03


def test_explicit_backend_does_not_fall_back() -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env.update(MUJOCO_GL="egl", __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json")
    env["PYTHONPATH"] = str(ROOT)
    code = (
        "from sim.gl import select_backend\n"
        "try:\n    select_backend()\nexcept Exception as e:\n    print('ERR', e)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    msg = res.stdout
    assert msg.startswith("ERR no headless OpenGL backend works. egl:"), msg + res.stderr
    assert "osmesa:" not in msg  # not tried
    assert "libegl1 libegl-mesa0 libgl1-mesa-dri" in msg and "unset MUJOCO_GL" in msg


def test_install_backend_after_mujoco_was_imported() -> None:
    """`import mujoco` with MUJOCO_GL unset binds mujoco.Renderer to GLFW (needs a display);
    install_backend() re-points it at the headless backend."""
    code = (
        "import mujoco, numpy as np\n"
        "from sim.gl import install_backend\n"
        "from sim.render import reference_scene\n"
        "be = install_backend()\n"
        "m = reference_scene()\n"
        "d = mujoco.MjData(m); mujoco.mj_forward(m, d)\n"
        "with mujoco.Renderer(m, 120, 160) as r:\n"
        "    r.update_scene(d); img = r.render()\n"
        "print('OK', be, len(np.unique(img.reshape(-1, 3), axis=0)))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = str(ROOT)
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-2000:]
    _, be, colors = res.stdout.split()[-3:]
    assert be == "egl" and int(colors) > 50
