"""``dexprefs report ID``: an iteration's report (the body of GET /api/v1/reports/{id}) as tables."""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from dexprefs.cli_support import fail

app = typer.Typer(
    help="Iteration reports: preferences, success rates, c_HF vs RM score.", subcommand_metavar=""
)


def read_report(iteration_id: int) -> Any:
    """The report through the service layer, on the configured database."""
    from server.config import get_settings
    from server.db.session import Database
    from server.services.errors import ServiceError
    from server.services.reports import iteration_report

    database = Database(get_settings())
    try:
        with database.session() as session:
            return iteration_report(session, iteration_id)
    except ServiceError as exc:
        raise fail(exc.message) from None
    finally:
        database.dispose()


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _num(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _stats(s: Any) -> str:
    if s is None:
        return "-"
    if s.mean is None:
        return "- (0 seeds)"
    return f"{s.mean:.3f} ± {s.std:.3f} ({s.seeds} seeds)"


def _tables(report: Any) -> list[Table]:
    pref = Table(title="Preference (eval labels)")
    for name in ("task", "seen", "paper", "Policy+RM", "Original", "Not Sure", "labels"):
        pref.add_column(name, justify="left" if name == "task" else "right")
    for row in report.preference.tasks:
        pref.add_row(
            row.task,
            "seen" if row.seen else "unseen",
            row.paper or "-",
            _pct(row.policy_rm),
            _pct(row.original),
            _pct(row.not_sure),
            str(row.labels),
        )
    pref.add_section()
    for name, label in (("seen", "seen"), ("unseen", "unseen"), ("paper_seen", "paper's seen"),
                        ("paper_unseen", "paper's unseen"), ("total", "total")):  # fmt: skip
        g = getattr(report.preference, name)
        if g is not None:
            pref.add_row(label, "", "", _pct(g.policy_rm), _pct(g.original), _pct(g.not_sure), str(g.labels))

    success = Table(title="Success rate (selected checkpoints, mean ± population std over seeds)")
    for name in ("task", "original", "fine-tuned"):
        success.add_column(name)
    for row in report.success:
        success.add_row(row.task, _stats(row.original), _stats(row.finetuned))

    consistency = Table(title="c_HF vs RM score")
    for name in ("policy", "task", "kind", "iteration", "c_HF", "M", "RM score"):
        consistency.add_column(name, justify="right" if name in ("c_HF", "M", "RM score") else "left")
    for row in report.consistency:
        consistency.add_row(
            str(row.policy_id),
            row.task,
            row.kind,
            "-" if row.iteration_id is None else str(row.iteration_id),
            _num(row.c_hf),
            str(row.comparisons),
            _num(row.rm_score),
        )
    consistency.add_section()
    for row in report.consistency_sets:
        consistency.add_row(
            "set", row.task, row.kind, "", _num(row.c_hf), str(row.comparisons), _num(row.rm_score)
        )
    return [pref, success, consistency]


@app.callback(invoke_without_command=True, context_settings={"allow_interspersed_args": True})
def report(
    iteration_id: Annotated[int, typer.Argument(help="iteration id")],
    as_json: Annotated[bool, typer.Option("--json", help="print the raw report as JSON")] = False,
) -> None:
    """Print an iteration's report: preference table, success rates, c_HF beside the RM score."""
    shown = read_report(iteration_id)
    if as_json:
        typer.echo(json.dumps(shown.model_dump(mode="json", by_alias=True), indent=2))
        return
    out = Console()
    it = shown.iteration
    out.print(
        f"iteration {it.id} (index {it.index}): {it.status}, phase {it.phase}; tasks {', '.join(it.tasks)}"
    )
    rm = shown.reward_model
    if rm is not None:
        out.print(
            f"reward model {rm.id}: {rm.status}, val accuracy {_pct(rm.val_accuracy)}, "
            f"val loss {_num(rm.val_loss)}, {rm.labels if rm.labels is not None else '-'} labels"
        )
    labels = shown.labels
    line = f"labels: train {labels.train.in_}/{labels.train.wanted}"
    if labels.eval is not None:
        line += f", eval {labels.eval.in_}/{labels.eval.wanted}"
    out.print(line)
    ev = shown.evaluation
    if ev is None:
        out.print("not evaluated yet: POST /api/v1/iterations/{id}/evaluate".replace("{id}", str(it.id)))
    else:
        state = "analysed" if ev.analysed else f"analysis {ev.job_status or 'not sent'}"
        out.print(f"eval batch {ev.batch_id} ({ev.size} pairs), job {ev.job_id}: {state}")
    for table in _tables(shown):
        out.print(table)
    alpha = shown.labelers.krippendorff_alpha
    out.print(
        f"labelers: {len(shown.labelers.labelers)}, Krippendorff's alpha "
        f"{_num(alpha)} over {shown.labelers.pairs_with_two_or_more_labels} pairs with 2+ labels"
    )
