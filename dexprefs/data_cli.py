"""``dexprefs demo``, ``gold``, ``render`` and ``export``: data made, rendered and written out
from the command line."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TransferSpeedColumn

from dexprefs.cli_support import console, fail, first_line, load_settings
from dexprefs.services_cli import migrate


def demo(
    tasks: Annotated[
        list[str] | None,
        typer.Option(
            "--tasks",
            help="tasks to make clips of (repeatable or comma-separated; 'all' for every registered "
            "task) [default: HandOver, CatchUnderarm, ShadowHand]",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Create demo data: scripted hand motions on a few tasks, rendered, in a train batch of pairs.

    Each task gets `DEXPREFS_DEMO_SEEDS_PER_TASK` clips through its own camera, so `--tasks all` shows
    every task's scene in the labeling page.
    """
    from dexprefs import demo as demo_module

    chosen = demo_module.DEMO_TASKS if not tasks else demo_tasks(tasks)
    settings = load_settings()
    migrate()
    try:
        batch_id = demo_module.run(settings, console, chosen)
    except Exception as exc:  # noqa: BLE001
        raise fail(f"demo failed: {first_line(exc)}") from None
    console.print(f"demo batch {batch_id} is ready to label at /label")


def demo_tasks(names: list[str]) -> tuple[str, ...]:
    """The registered tasks that ``--tasks`` names, in order and once each; an unknown one exits 2."""
    import sim

    known = sim.list_tasks()
    wanted = [name.strip() for item in names for name in item.split(",") if name.strip()]
    if "all" in wanted:
        return tuple(known)
    unknown = [name for name in wanted if name not in known]
    if unknown or not wanted:
        raise fail(
            f"--tasks: unknown task {unknown[0]!r}; known: {', '.join(known)}"
            if unknown
            else "--tasks: no task named",
            2,
        )
    return tuple(dict.fromkeys(wanted))


def gold(
    from_batch: Annotated[int, typer.Option(help="take source trajectories from this batch's pairs")],
    pairs: Annotated[int, typer.Option(min=1, help="gold pairs to make")] = 5,
    jitter: Annotated[float, typer.Option(min=0.0, help="joint noise std (rad)")] = 0.08,
    labels_per_pair: Annotated[int | None, typer.Option(min=1)] = None,
) -> None:
    """Make a gold batch: trajectories against copies with joint jitter (the original is better)."""
    from rich.progress import MofNCompleteColumn

    from server.artifacts import ArtifactStore
    from server.db.models import Batch
    from server.db.session import Database
    from server.repositories import batches as batches_repo
    from worker.gold import make_gold_batch

    settings = load_settings()
    database = Database(settings)
    try:
        with database.session() as session:
            if session.get(Batch, from_batch) is None:
                raise fail(f"batch {from_batch} not found")
            sources = batches_repo.trajectory_ids_by_first_pair(session, from_batch)[:pairs]
        columns = (TextColumn("gold pairs"), BarColumn(), MofNCompleteColumn())
        with Progress(*columns, console=console, transient=True) as progress:
            bar = progress.add_task("gold", total=len(sources))
            batch_id = make_gold_batch(
                database,
                ArtifactStore(settings.artifacts_dir),
                sources,
                labels_per_pair=labels_per_pair or settings.labels_per_pair,
                std_rad=jitter,
                progress=lambda done, total: progress.update(bar, completed=done),
            )
    except ValueError as exc:
        raise fail(str(exc)) from None
    finally:
        database.dispose()
    console.print(f"gold batch {batch_id}: {len(sources)} pairs")


def render(
    trajectory: Annotated[int | None, typer.Option(help="a stored trajectory id")] = None,
    npz: Annotated[
        Path | None, typer.Argument(help="or an .npz with qpos", exists=True, dir_okay=False)
    ] = None,
    task: Annotated[str | None, typer.Option(help="the task of the .npz (if it does not say)")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="clip to write (for an .npz)")] = None,
) -> None:
    """Render a stored trajectory (into the artifact store and its row) or an .npz to a clip."""
    from rich.progress import MofNCompleteColumn, TimeElapsedColumn

    if (trajectory is None) == (npz is None):
        raise fail("give either --trajectory ID or an .npz file", 2)
    columns = (TextColumn("render"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        bar = progress.add_task("render", total=None)

        def advance(done: int, total: int) -> None:
            progress.update(bar, completed=done, total=total)

        try:
            if trajectory is not None:
                from server.artifacts import ArtifactStore
                from server.db.session import Database
                from worker.rendering import render_stored_trajectory

                settings = load_settings()
                database = Database(settings)
                try:
                    outcome = render_stored_trajectory(
                        database, ArtifactStore(settings.artifacts_dir), trajectory, progress=advance
                    )
                finally:
                    database.dispose()
                written = settings.artifacts_dir / outcome.video_path
                note = "" if outcome.rendered else " (already rendered)"
            else:
                from sim.video import render_npz

                info = render_npz(npz, out, task=task, progress=advance)
                written, note = Path(info.path), f" ({info.num_frames} frames, {info.pipeline_fps:.0f} fps)"
        except Exception as exc:  # noqa: BLE001
            raise fail(f"render failed: {first_line(exc)}") from None
    console.print(f"wrote {written}{note}")


def export(
    out: Annotated[Path, typer.Option("--out", "-o", help="zip file to write")] = Path(
        "dexprefs-preferences.zip"
    ),
    batch: Annotated[int | None, typer.Option(help="only this batch")] = None,
) -> None:
    """Write the preference dataset (Parquet tables, npz arrays, dataset card) to a zip file."""
    from server.artifacts import ArtifactStore
    from server.db.models import Batch
    from server.db.session import Database
    from server.services.exports import stream_preferences

    settings = load_settings()
    database = Database(settings)
    try:
        if batch is not None:
            with database.session() as session:
                if session.get(Batch, batch) is None:
                    raise fail(f"batch {batch} not found")
        tmp = out.with_name(out.name + ".part")
        written = 0
        columns = (TextColumn("export"), BarColumn(), DownloadColumn(), TransferSpeedColumn())
        with Progress(*columns, console=console, transient=True) as progress, open(tmp, "wb") as fh:
            task = progress.add_task("export", total=None)
            for chunk in stream_preferences(database.sessions, ArtifactStore(settings.artifacts_dir), batch):
                fh.write(chunk)
                written += len(chunk)
                progress.update(task, completed=written)
        tmp.replace(out)
    finally:
        database.dispose()
    console.print(f"wrote {out} ({written / 1e6:.1f} MB)")
