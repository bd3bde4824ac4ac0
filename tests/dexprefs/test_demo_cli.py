"""``dexprefs demo --tasks``: clips of the named tasks, each through its own camera, in one batch."""

from __future__ import annotations

import io

import numpy as np
import pytest
from rich.console import Console
from sqlalchemy import select
from typer.testing import CliRunner

import sim
from dexprefs.data_cli import demo_tasks


def test_demo_tasks_reads_repeated_and_comma_separated_names_once_each_and_all():
    assert demo_tasks(["Switch,PushBlock", " Switch", "Pen"]) == ("Switch", "PushBlock", "Pen")
    assert demo_tasks(["all"]) == tuple(sim.list_tasks())


@pytest.mark.parametrize(
    ("value", "needle"), [("NoSuchTask", "unknown task 'NoSuchTask'"), (",", "no task named")]
)
def test_an_unknown_task_exits_2_in_one_line_before_any_data_is_made(tmp_path, monkeypatch, value, needle):
    from dexprefs.cli import app

    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(
        app, ["demo", "--tasks", value], env={"DEXPREFS_DATA_DIR": str(tmp_path / "var")}
    )
    assert result.exit_code == 2, result.output
    assert needle in result.output and "--tasks" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "var").exists()


@pytest.mark.slow
def test_demo_of_two_new_tasks_stores_rendered_clips_paired_within_each_task(settings):
    from dexprefs import demo as demo_module
    from server.artifacts import ArtifactStore
    from server.db.models import Pair, Trajectory
    from server.db.session import Database

    settings = settings.model_copy(update={"demo_seeds_per_task": 2, "demo_max_steps": 12})
    batch_id = demo_module.run(settings, Console(file=io.StringIO()), ("Switch", "DoorOpenInward"))

    db, store = Database(settings), ArtifactStore(settings.artifacts_dir)
    try:
        with db.session() as session:
            pairs = session.scalars(select(Pair).where(Pair.batch_id == batch_id)).all()
            ids = {i for p in pairs for i in (p.trajectory_a_id, p.trajectory_b_id)}
            clips = {t.id: t for t in session.scalars(select(Trajectory).where(Trajectory.id.in_(ids)))}
        assert sorted(t.task for t in clips.values()) == [
            "DoorOpenInward", "DoorOpenInward", "Switch", "Switch",
        ]  # fmt: skip
        assert sorted(p.task for p in pairs) == ["DoorOpenInward", "Switch"]  # one pair of 2 clips each
        assert all(clips[p.trajectory_a_id].task == clips[p.trajectory_b_id].task == p.task for p in pairs)
        for trajectory in clips.values():
            assert trajectory.video_path is not None, trajectory.task
            clip = store.path(trajectory.video_path).read_bytes()
            assert clip[4:8] == b"ftyp" and len(clip) > 1000, trajectory.task
            with np.load(store.path(trajectory.npz_path)) as arrays:
                joint_pos = arrays["joint_pos"]
            assert joint_pos.shape[1:] == (2, 24) and np.isfinite(joint_pos).all()
    finally:
        db.dispose()
