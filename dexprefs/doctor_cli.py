"""``dexprefs doctor``: what this machine gives DexPrefs, each part checked by using it.

Versions (Python, DexPrefs, torch, MuJoCo; JAX, MJX and MuJoCo Warp when installed), compute (CPU
cores, CUDA devices, JAX devices), the simulator (one HandOver env stepped; with the gpu extra, its
model also put on a MuJoCo Warp device), headless rendering (each
OpenGL backend renders a frame), video encoding (an H.264 clip written), and the services of the
current settings (the database and its schema, the broker, the result backend, the artifact
folder). A check that the loop cannot run without is *required*; the command exits 1 when one of
those fails, so scripts can gate on it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from dexprefs.cli_support import first_line, load_settings, redacted

if TYPE_CHECKING:
    from server.config import Settings

OPTIONAL_PACKAGES = ("jax", "jaxlib", "mujoco-mjx", "mujoco-warp", "warp-lang")
"""The packages of a GPU install (issue 17's `gpu` extra); reported when present, never required."""


@dataclass(frozen=True)
class Check:
    """One line of the report."""

    name: str
    ok: bool
    detail: str
    required: bool = True
    """Whether the loop needs it: a failed required check makes the command exit 1."""


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _guarded(name: str, required: bool, probe: Callable[[], tuple[bool, str]]) -> Check:
    """Run ``probe`` and turn anything it raises into a failed check that names the error."""
    try:
        ok, detail = probe()
    except Exception as exc:  # noqa: BLE001  (a doctor reports failures, it does not raise them)
        ok, detail = False, f"{exc.__class__.__name__}: {first_line(exc)}"
    return Check(name, ok, detail, required)


def version_checks() -> list[Check]:
    """Python, DexPrefs and the required libraries, then the optional GPU packages that are installed."""
    checks = [
        Check("python", True, f"{platform.python_version()} ({sys.executable})"),
        Check("dexprefs", True, _version("dexprefs") or "not installed as a package (running from source)"),
    ]
    for package in ("torch", "mujoco", "numpy"):
        found = _version(package)
        checks.append(Check(package, found is not None, found or "not installed"))
    installed = {p: v for p in OPTIONAL_PACKAGES if (v := _version(p)) is not None}
    checks.append(
        Check(
            "gpu packages",
            bool(installed),
            ", ".join(f"{p} {v}" for p, v in installed.items()) or f"none of {', '.join(OPTIONAL_PACKAGES)}",
            required=False,
        )
    )
    return checks


def _torch_devices() -> tuple[bool, str]:
    import torch

    cores = f"{os.cpu_count()} CPU cores, torch {torch.get_num_threads()} threads"
    if not torch.cuda.is_available():
        return True, f"{cores}; no CUDA device (torch {torch.__version__}): PPO and the RM train on the CPU"
    names = [
        f"{torch.cuda.get_device_name(i)} ({torch.cuda.get_device_properties(i).total_memory / 2**30:.0f} GiB)"
        for i in range(torch.cuda.device_count())
    ]
    return True, f"{cores}; CUDA {torch.version.cuda}: {', '.join(names)}"


def _jax_devices() -> tuple[bool, str]:
    if _version("jax") is None:
        return False, "JAX is not installed"
    import jax

    return True, ", ".join(f"{d.platform}:{d.id}" for d in jax.devices())


def _simulator() -> tuple[bool, str]:
    import numpy as np

    import sim

    env = sim.make("HandOver", num_envs=1, seed=0, nthread=1)
    try:
        env.reset()
        actions = np.zeros((1, env.act_dim))
        steps = 50
        started = time.perf_counter()
        for _ in range(steps):
            obs, reward, _done, _info = env.step(actions)
        rate = steps / (time.perf_counter() - started)
        finite = bool(np.isfinite(obs).all() and np.isfinite(reward).all())
    finally:
        env.close()
    detail = f"backend mujoco (the C library): HandOver, {rate:.0f} control steps/s on one env"
    return finite, detail if finite else f"{detail}, but NaN in the observations or reward"


def _warp_simulator() -> tuple[bool, str]:
    """HandOver's model put on the best Warp device, without stepping (a cold kernel build takes minutes)."""
    if _version("mujoco-warp") is None:
        return (
            False,
            "mujoco-warp is not installed: sim.make(..., backend='warp') needs pip install -e '.[gpu]'",
        )
    import warp

    import sim
    from sim.warp_physics import WarpPhysics

    warp.config.log_level = warp.LOG_WARNING
    devices = [str(d) for d in warp.get_devices()]
    device = "cuda" if warp.is_cuda_available() else "cpu"
    WarpPhysics(sim.build_model("HandOver"), 1, 2, device=device)
    use = "" if device == "cuda" else " (Warp's CPU device: for tests, slower than the C backend)"
    return True, f"backend warp: HandOver's model on {device}{use}; Warp devices {', '.join(devices)}"


def render_checks() -> list[Check]:
    """Each headless OpenGL backend renders a frame in its own process; one working is enough."""
    from sim import gl

    checks = []
    for backend in gl.BACKENDS:
        reason = gl.probe_backend(backend)
        checks.append(
            Check(f"render {backend}", reason is None, "renders" if reason is None else reason, False)
        )
    working = [c.name.removeprefix("render ") for c in checks if c.ok]
    checks.append(
        Check(
            "rendering",
            bool(working),
            f"videos render with {working[0]}"
            if working
            else "no OpenGL backend works: no video can be made",
        )
    )
    return checks


def _video() -> tuple[bool, str]:
    import numpy as np

    from sim.encoding import VideoWriter

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "probe.mp4"
        writer = VideoWriter(path, 64, 48)
        for i in range(8):
            writer.write(np.full((48, 64, 3), 30 * i, dtype=np.uint8))
        writer.close()
        head = path.read_bytes()[:12]
    return head[4:8] == b"ftyp", "H.264 MP4 clips encode" if head[
        4:8
    ] == b"ftyp" else "the clip is not an MP4"


def service_checks(settings: Settings) -> list[Check]:
    """The database (reachable, at the newest schema), the broker, the result backend, the artifacts."""
    from sqlalchemy import create_engine
    from sqlalchemy.engine import make_url

    from server.broker import broker_status, result_backend_status
    from server.migrate import head_revision
    from server.repositories import health as health_repo

    def database() -> tuple[bool, str]:
        url = make_url(settings.database_url)
        if url.get_backend_name() == "sqlite" and url.database and not Path(url.database).exists():
            return False, f"{url.database} does not exist yet: run dexprefs migrate (make run does)"
        engine = create_engine(settings.database_url)
        try:
            with engine.connect() as connection:
                if not health_repo.has_schema_table(connection):
                    return False, f"{redacted(settings.database_url)} has no schema: run dexprefs migrate"
                revision = health_repo.schema_revision(connection)
        finally:
            engine.dispose()
        where = redacted(settings.database_url)
        if revision != head_revision():
            return (
                False,
                f"{where}: schema at {revision or 'nothing'}, not {head_revision()}: run dexprefs migrate",
            )
        return True, f"{where}, schema {revision}"

    def artifacts() -> tuple[bool, str]:
        root = Path(settings.artifacts_dir)
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".doctor-"):
            pass
        return True, f"{root} is writable"

    def broker() -> tuple[bool, str]:
        ok, detail = broker_status(settings.broker_url)
        return ok, f"{redacted(settings.broker_url)}: {detail}"

    def results() -> tuple[bool, str]:
        ok, detail = result_backend_status(settings.result_backend)
        return ok, f"{redacted(settings.result_backend)}: {detail}"

    return [
        _guarded("database", True, database),
        _guarded("broker", True, broker),
        _guarded("result backend", True, results),
        _guarded("artifacts", True, artifacts),
    ]


def diagnose(settings: Settings) -> list[Check]:
    """Every check, in the order the report shows them."""
    return [
        *version_checks(),
        _guarded("compute", True, _torch_devices),
        _guarded("jax devices", False, _jax_devices),
        _guarded("simulator", True, _simulator),
        _guarded("simulator warp", False, _warp_simulator),
        *render_checks(),
        _guarded("video", True, _video),
        *service_checks(settings),
    ]


def doctor(
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object instead of the table")] = False,
) -> None:
    """Check what this machine gives DexPrefs: versions, devices, simulator, rendering, video, services.

    Exits 1 when a required check fails (optional ones, such as a second OpenGL backend or the GPU
    packages, are reported only).
    """
    settings = load_settings()
    checks = diagnose(settings)
    healthy = all(c.ok for c in checks if c.required)
    if as_json:
        print(json.dumps({"ok": healthy, "checks": [asdict(c) for c in checks]}))
    else:
        table = Table("check", "", "detail", show_lines=False, highlight=False)
        for c in checks:
            mark = (
                "[green]ok[/green]" if c.ok else ("[red]FAIL[/red]" if c.required else "[yellow]no[/yellow]")
            )
            table.add_row(c.name, mark, c.detail)
        Console().print(table)
        failed = [c.name for c in checks if c.required and not c.ok]
        print("all required checks pass" if healthy else f"required checks failed: {', '.join(failed)}")
    if not healthy:
        raise typer.Exit(1)
