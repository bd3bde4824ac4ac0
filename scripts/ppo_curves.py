"""`dexprefs train` runs side by side: one figure, and a markdown table (the plots and tables of docs/ppo.md).

    .venv/bin/python scripts/ppo_curves.py OUT.png TASK LABEL=RUN_DIR [LABEL=RUN_DIR ...] [--title T]
        [--at 250000 500000] [--first 0.5 0.9] [--no-reference]

The table has, per run and per `--at` budget, the training return and success (the last 100
episodes at the first iteration that reaches the budget), the deterministic evaluation of the last
checkpoint at or before it, and the run's wall time and env steps/s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from worker.training.ppo.curve import CurveWriter, plot_curves  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("png", type=Path)
    ap.add_argument("task")
    ap.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    ap.add_argument("--title", default=None)
    ap.add_argument(
        "--no-reference", action="store_true", help="leave out Bi-DexHands' points (linear x axis)"
    )
    ap.add_argument("--at", type=float, nargs="+", default=[], help="env-step budgets for the table")
    ap.add_argument(
        "--first", type=float, nargs="+", default=[], help="eval success levels: env steps when first reached"
    )
    args = ap.parse_args()
    runs = {}
    for spec in args.runs:
        label, sep, folder = spec.partition("=")
        if not sep:
            ap.error(f"{spec!r}: expected LABEL=RUN_DIR")
        rows = CurveWriter(Path(folder) / "curve.csv").rows()
        if not rows:
            ap.error(f"{folder}: no curve.csv rows")
        runs[label] = rows
    print(plot_curves(runs, args.task, args.png, title=args.title, reference=not args.no_reference))
    if args.at or args.first:
        print(markdown_table(runs, args.at, args.first))


def _at(rows: list[dict[str, str]], budget: float) -> tuple[dict[str, str] | None, dict[str, str] | None]:
    """The first row at or past `budget` and the last evaluated row at or before that row."""
    reached = next((r for r in rows if float(r["global_step"]) >= budget), None)
    if reached is None:
        return None, None
    evals = [r for r in rows if r["eval_success_rate"] and int(r["iteration"]) <= int(reached["iteration"])]
    return reached, (evals[-1] if evals else None)


def first_reached(rows: list[dict[str, str]], level: float) -> str:
    """Env steps (and training wall minutes) of the first checkpoint whose eval success >= level."""
    for r in rows:
        if r["eval_success_rate"] and float(r["eval_success_rate"]) >= level:
            return f"{float(r['global_step']) / 1e6:.2f}M ({float(r['wall_s']) / 60:.0f} min)"
    return "not yet"


def markdown_table(runs: dict[str, list[dict[str, str]]], budgets: list[float], levels: list[float]) -> str:
    head = ["run"]
    for b in budgets:
        tag = f"{b / 1e6:g}M"
        head += [f"return {tag}", f"success {tag}", f"eval success {tag} (return)"]
    head += [f"first eval success >= {level:g}" for level in levels]
    head += ["env steps", "wall", "env steps/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def num(value: str | None, spec: str) -> str:
        return "-" if value in (None, "") else format(float(value), spec)

    for label, rows in runs.items():
        cells = [label]
        for b in budgets:
            reached, evaluated = _at(rows, b)
            cells += [
                num(reached and reached["episode_return"], ".1f"),
                num(reached and reached["success_rate"], ".2f"),
            ]
            cells.append(
                "-"
                if evaluated is None
                else f"{float(evaluated['eval_success_rate']):.2f} ({float(evaluated['eval_return']):.1f})"
            )
        cells += [first_reached(rows, level) for level in levels]
        last = rows[-1]
        wall = float(last["wall_s"])
        cells += [
            f"{float(last['global_step']) / 1e6:.2f}M",
            f"{wall / 60:.1f} min",
            f"{float(last['global_step']) / wall:.0f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
