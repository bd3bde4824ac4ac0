"""Browser-playable clips of stored trajectories: render with :class:`sim.render.Renderer`, encode with
:mod:`sim.encoding` while the next frames render.

* One frame per stored control step (replay of ``qpos``, never re-simulation); playback at
  ``VideoConfig.fps`` (default 30, i.e. half speed for the 60 Hz control rate, so fingers are easy to follow).
* H.264 MP4 by default, VP9 WebM as an option, a poster per clip, atomic output (:mod:`sim.encoding`).
* Overlap: the caller's thread renders (it owns the GL context) and hands each frame to an encoder thread
  through a bounded queue; flipping, RGB->YUV conversion, encoding and muxing happen there.  PyAV and
  MuJoCo's renderer release the GIL, so on two or more cores the pipeline runs at the renderer's speed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from sim.cameras import CameraPreset, RenderConfig, camera_for_task
from sim.encoding import ClipInfo, VideoConfig, VideoWriter, clip_info, poster_index
from sim.render import CameraLike, Renderer

__all__ = ["ClipInfo", "VideoConfig", "render_clip", "render_npz", "render_task_clip"]


def render_clip(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    out_path: str | os.PathLike[str],
    *,
    camera: CameraLike = None,
    config: RenderConfig | None = None,
    video: VideoConfig | None = None,
    mocap_pos: np.ndarray | None = None,
    mocap_quat: np.ndarray | None = None,
    renderer: Renderer | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ClipInfo:
    """Render the stored pose sequence ``qpos [H, nq]`` (one frame per row) of ``model`` to a clip.

    ``camera`` as in :class:`sim.render.Renderer` (default: fitted :class:`CameraPreset`; pass
    ``sim.cameras.camera_for_task(task)`` for a task's preset).  ``renderer`` reuses an open renderer
    (its config and camera win; its camera is refitted for this clip if it came from a preset).
    ``progress(done, total)`` is called after each rendered frame.  Returns :class:`ClipInfo`.
    """
    video = video or VideoConfig()
    seq = np.asarray(qpos, dtype=np.float64)
    if seq.ndim != 2 or len(seq) == 0:
        raise ValueError(f"qpos must be a non-empty [H, nq] array, got shape {seq.shape}")
    t0 = time.perf_counter()
    own = renderer is None
    r = renderer if renderer is not None else Renderer(model, config, camera)
    try:
        if seq.shape[1] != r.model.nq:
            raise ValueError(f"qpos has {seq.shape[1]} columns, model nq is {r.model.nq}")
        r.fit(seq, mocap_pos=mocap_pos, mocap_quat=mocap_quat)  # refits a preset camera; else a no-op
        n = len(seq)
        cfg = r.config
        writer = VideoWriter(
            out_path, cfg.width, cfg.height, video, poster_index=poster_index(n, video.poster_frame)
        )
        render_s = 0.0
        with writer:
            last = time.perf_counter()

            def sink(i: int, frame: np.ndarray) -> None:
                nonlocal render_s, last
                now = time.perf_counter()
                render_s += now - last
                writer.write(frame, bottom_up=True)
                if progress is not None:
                    progress(i + 1, n)
                last = time.perf_counter()

            r.render_sequence(seq, mocap_pos=mocap_pos, mocap_quat=mocap_quat, sink=sink, raw=True)
        return clip_info(
            writer, video, n, cfg.width, cfg.height, t0, render_s=render_s, backend=r.backend, camera=r.fitted
        )
    finally:
        if own:
            r.close()


def render_task_clip(
    task: str,
    qpos: np.ndarray,
    out_path: str | os.PathLike[str],
    *,
    config: RenderConfig | None = None,
    video: VideoConfig | None = None,
    camera: CameraLike = None,
    progress: Callable[[int, int], None] | None = None,
) -> ClipInfo:
    """:func:`render_clip` for a registered task: its scene (``sim.build_model(task)``) and its camera
    preset (``camera_for_task(task)``) unless ``camera`` is given.  ``ClipInfo.extra["task"]`` = task."""
    from sim.registry import build_model

    model = build_model(task)
    info = render_clip(
        model,
        qpos,
        out_path,
        camera=camera if camera is not None else camera_for_task(task),
        config=config,
        video=video,
        progress=progress,
    )
    info.extra["task"] = task
    return info


def render_npz(
    npz_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str] | None = None,
    *,
    task: str | None = None,
    config: RenderConfig | None = None,
    video: VideoConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ClipInfo:
    """Render a stored trajectory file: ``qpos [H, nq]`` and, unless ``task`` is given, a ``task``
    string from the ``.npz``.  ``out_path`` defaults to the ``.npz`` path with ``.mp4``."""
    with np.load(npz_path, allow_pickle=False) as z:
        if "qpos" not in z:
            raise ValueError(f"{npz_path}: no 'qpos' array (keys: {sorted(z.files)})")
        qpos = np.array(z["qpos"], dtype=np.float64)
        if task is None:
            if "task" not in z:
                raise ValueError(f"{npz_path}: no 'task' entry; pass task=...")
            task = str(z["task"])
    out = Path(out_path) if out_path is not None else Path(npz_path).with_suffix(".mp4")
    return render_task_clip(task, qpos, out, config=config, video=video, progress=progress)


# re-exported for convenience
__all__ += ["CameraPreset", "RenderConfig"]
