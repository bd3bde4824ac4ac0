"""Render a stored trajectory to its clip and poster, and record them in its row (idempotent)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.artifacts import ArtifactStore
from server.db.models import Trajectory, VideoStatus
from server.db.session import Database


@dataclass(frozen=True)
class RenderOutcome:
    trajectory_id: int
    video_path: str
    rendered: bool
    """False when the clip already existed and nothing was rendered."""
    frames: int = 0
    seconds: float = 0.0


class NothingToRender(ValueError):
    pass


def render_stored_trajectory(
    db: Database,
    store: ArtifactStore,
    trajectory_id: int,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> RenderOutcome:
    """Replay the trajectory's stored ``qpos`` (one frame per control step) into an H.264 MP4 and a
    poster under ``trajectories/<id>/``; a clip that exists is not rendered again."""
    from sim.video import render_task_clip

    with db.session() as session:
        trajectory = session.get(Trajectory, trajectory_id)
        if trajectory is None:
            raise NothingToRender(f"trajectory {trajectory_id} does not exist")
        if (
            trajectory.video_status == VideoStatus.ready
            and trajectory.video_path
            and store.exists(trajectory.video_path)
        ):
            return RenderOutcome(trajectory_id, trajectory.video_path, rendered=False)
        task, npz_path = trajectory.task, trajectory.npz_path
        trajectory.video_status = VideoStatus.rendering
        session.commit()

    try:
        with np.load(store.path(npz_path), allow_pickle=False) as arrays:
            if "qpos" not in arrays:
                raise NothingToRender(
                    f"trajectory {trajectory_id} has no qpos to replay (keys: {sorted(arrays.files)})"
                )
            qpos = np.array(arrays["qpos"], dtype=np.float64)
        relative = f"trajectories/{trajectory_id}/video.mp4"
        out = store.path(relative)
        out.parent.mkdir(parents=True, exist_ok=True)
        info = render_task_clip(task, qpos, out, progress=progress)
    except BaseException:
        with db.session() as session:
            row = session.get(Trajectory, trajectory_id)
            if row is not None:
                row.video_status = VideoStatus.failed
                session.commit()
        raise

    with db.session() as session:
        row = session.get(Trajectory, trajectory_id)
        assert row is not None
        row.video_path = relative
        row.poster_path = (
            f"trajectories/{trajectory_id}/{Path(info.poster_path).name}" if info.poster_path else None
        )
        row.video_status = VideoStatus.ready
        session.commit()
    return RenderOutcome(trajectory_id, relative, rendered=True, frames=info.num_frames, seconds=info.wall_s)
