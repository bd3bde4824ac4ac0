"""Frames/s of the whole render + encode pipeline vs the bare ``mujoco.Renderer`` loop.

Both run in this process on the same scene, poses, camera, resolution and render flags (shadows and
reflections off, no MSAA, the renderer's private model copy).  The baseline is the loop a user would write:
set ``qpos``, compute kinematics, ``mujoco.Renderer.update_scene`` + ``render`` (which reads the pixels
back and flips them) and nothing else.  The pipeline is ``sim.video.render_clip``: replay of the stored
``qpos``, H.264 (or VP9) encoding on a second thread, muxing with ``+faststart``, the poster image and
the atomic rename -- everything a clip costs.  Rounds alternate baseline and pipeline so that load from
other processes hits both alike; the medians of the fps and of the paired per-round ratios are reported.

Goal: ratio = pipeline / baseline >= 0.9.  The last line printed is one JSON object
``{"metric", "value", "baseline", "ratio", "unit"}``.

    .venv/bin/python bench/render_throughput.py [--task NAME] [--steps 120] [--rounds 5] [--gl egl|osmesa]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _scene(task: str | None, steps: int, seed: int) -> tuple[Any, np.ndarray, str]:
    import mujoco

    import sim

    build = getattr(sim, "build_model", None)
    tasks = sim.list_tasks() if hasattr(sim, "list_tasks") else []
    if build is not None and tasks and (task is None or task in tasks):
        name = task or ("HandOver" if "HandOver" in tasks else tasks[0])  # two hands and an object
        model = build(name)
        try:
            from sim.rollout import scripted_rollout

            parts: list[np.ndarray] = []
            k = 0
            while sum(len(p) for p in parts) < steps and k < 50:  # episodes end early: chain seeds
                parts.append(np.asarray(scripted_rollout(name, seed=seed + k, max_steps=steps)["qpos"]))
                k += 1
            qpos = np.concatenate(parts).astype(np.float64)[:steps]
            if len(qpos) >= 2:
                return model, qpos, name
        except Exception as exc:  # noqa: BLE001 - fall back to a random-control replay
            print(f"scripted_rollout({name!r}) unavailable ({exc}); random controls", file=sys.stderr)
    else:
        if task is not None:
            raise SystemExit(f"task {task!r} is not registered (sim.list_tasks() = {tasks})")
        from sim.render import reference_scene

        model, name = reference_scene(), "reference_two_hands_egg"
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    qs = np.empty((steps, model.nq))
    lo, hi = model.actuator_ctrlrange.T if model.nu else (np.zeros(0), np.zeros(0))
    ctrl = rng.uniform(lo, hi)
    n_sub = max(1, round((1.0 / 60.0) / model.opt.timestep))
    for t in range(steps):
        if t % 20 == 0:
            ctrl = rng.uniform(lo, hi)
        data.ctrl[:] = ctrl
        for _ in range(n_sub):
            mujoco.mj_step(model, data)
        qs[t] = data.qpos
    return model, qs, name


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--task",
        default=None,
        help="a registered task (default: HandOver, else the first, else a reference scene)",
    )
    ap.add_argument("--steps", type=int, default=120, help="frames per clip")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--codec", choices=("h264", "vp9"), default="h264")
    ap.add_argument("--gl", choices=("egl", "osmesa"), default=None, help="default: MUJOCO_GL or auto")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from sim.gl import install_backend

    backend = install_backend(args.gl)  # mujoco.Renderer (the baseline) uses the same GL backend

    import mujoco

    from sim.cameras import RenderConfig
    from sim.render import Renderer
    from sim.video import VideoConfig, render_clip

    model, qpos, name = _scene(args.task, args.steps, args.seed)
    cfg = RenderConfig(width=args.width, height=args.height)
    video = VideoConfig(codec=args.codec)
    ours = Renderer(model, cfg)
    fitted = ours.fit(qpos)
    assert fitted is not None
    cam = fitted.to_mjv()
    base = mujoco.Renderer(ours.model, cfg.height, cfg.width)
    bdata = mujoco.MjData(ours.model)
    n = len(qpos)

    def baseline() -> float:
        t0 = time.perf_counter()
        for q in qpos:
            bdata.qpos[:] = q
            mujoco.mj_kinematics(ours.model, bdata)
            mujoco.mj_comPos(ours.model, bdata)
            mujoco.mj_camlight(ours.model, bdata)
            base.update_scene(bdata, cam)
            base.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            base.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            base.render()
        return n / (time.perf_counter() - t0)

    tmp = Path(tempfile.mkdtemp(prefix="render_bench_"))
    suffix = ".mp4" if args.codec == "h264" else ".webm"

    def pipeline(i: int) -> float:
        t0 = time.perf_counter()
        info = render_clip(model, qpos, tmp / f"clip{i}{suffix}", renderer=ours, video=video)
        wall = time.perf_counter() - t0
        assert info.num_frames == n
        return n / wall

    # warm up both paths (shader compilation, first-touch of buffers)
    for q in qpos[:5]:
        ours.render_qpos(q)
    bdata.qpos[:] = qpos[0]
    mujoco.mj_kinematics(ours.model, bdata)
    base.update_scene(bdata, cam)
    base.render()

    b_fps: list[float] = []
    p_fps: list[float] = []
    for i in range(args.rounds):
        first, second = (baseline, pipeline) if i % 2 == 0 else (pipeline, baseline)
        a = first(i) if first is pipeline else first()  # type: ignore[call-arg]
        b = second(i) if second is pipeline else second()  # type: ignore[call-arg]
        bf, pf = (a, b) if first is baseline else (b, a)
        b_fps.append(bf)
        p_fps.append(pf)
        print(f"round {i}: baseline {bf:6.1f} fps  pipeline {pf:6.1f} fps  ratio {pf / bf:.3f}")
    base.close()
    ours.close()
    b_med = statistics.median(b_fps)
    p_med = statistics.median(p_fps)
    # median of the paired per-round ratios: robust to load from other processes drifting between rounds
    ratio = statistics.median(p / b for p, b in zip(p_fps, b_fps, strict=True))
    size = sum(f.stat().st_size for f in tmp.glob(f"clip*{suffix}")) / max(1, args.rounds)
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()
    print(
        f"scene {name} ({n} frames, {cfg.width}x{cfg.height}, GL {backend}, {args.codec}, "
        f"~{size / 1024:.0f} KiB per clip): baseline {b_med:.1f} fps, pipeline {p_med:.1f} fps, "
        f"ratio {ratio:.3f} (goal >= 0.9)"
    )
    print(
        json.dumps(
            {
                "metric": f"render_encode_fps_{cfg.width}x{cfg.height}_{name}_{args.codec}_{backend}",
                "value": round(p_med, 2),
                "baseline": round(b_med, 2),
                "ratio": round(ratio, 3),
                "unit": "frames/s",
            }
        )
    )


if __name__ == "__main__":
    main()
