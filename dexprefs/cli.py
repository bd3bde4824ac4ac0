"""The ``dexprefs`` command. Nothing imports this module; it ties server, worker and sim together.

Each command lives in a ``*_cli.py`` module beside it; this one puts them on one Typer app, in the
order ``dexprefs --help`` lists them.
"""

from __future__ import annotations

import typer

from dexprefs.data_cli import demo, export, gold, render
from dexprefs.doctor_cli import doctor
from dexprefs.evaluate_cli import evaluate
from dexprefs.iterations_cli import app as iteration_app
from dexprefs.report_cli import app as report_app
from dexprefs.services_cli import migrate, serve, up, worker
from dexprefs.simulate_cli import simulate
from dexprefs.teach_cli import teach
from dexprefs.train_cli import train
from dexprefs.user_cli import app as user_app

app = typer.Typer(
    help="DexPrefs: human preferences for human-like dexterous robot hands.", no_args_is_help=True
)
app.add_typer(user_app, name="user")
app.add_typer(iteration_app, name="iteration")
app.command("teach")(teach)
app.command("train")(train)
app.command("evaluate")(evaluate)
app.add_typer(report_app, name="report")
app.command("migrate")(migrate)
app.command("serve")(serve)
app.command("worker")(worker)
app.command("up")(up)
app.command("demo")(demo)
app.command("gold")(gold)
app.command("render")(render)
app.command("export")(export)
app.command("simulate")(simulate)
app.command("doctor")(doctor)


if __name__ == "__main__":
    app()
