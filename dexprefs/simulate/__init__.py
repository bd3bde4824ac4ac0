"""``dexprefs simulate``: the whole loop without people, judged by the teachers' hidden criteria.

The command (``dexprefs/cli.py``) starts an API server and Celery workers on the configured
database with ``dexprefs.services.launched`` (or uses a running server); this package creates
synthetic-teacher accounts and runs N iterations end to end through the public HTTP API
only: POST an iteration, let the teachers label its train batch, POST evaluate on every iteration
that fine-tuned with an RM (the teachers label that batch too), wait for the RM and the analysis,
then read the report and the preference export. What it writes to the report folder:

- ``iteration-<k>/report.json``: the server's report (``GET /api/v1/reports/{id}``);
- ``iteration-<k>/learning_curves.png``: the dashboard's plot;
- ``summary.json``: per iteration the labels, the RM's held-out accuracy against each teacher,
  each teacher's preference for Policy+RM vs Original, success rates, each criterion per policy
  set, wall-clock per phase; ``summary.md``: the same as tables;
- ``preference.png``, ``criteria.png``, ``rm_accuracy.png``;
- with ``arms`` in the config, ``arms/<name>/iteration-<k>/`` for each baseline arm (from iteration
  2 on: the arm's previous policies fine-tuned under its own reward with the RM that fine-tunes
  the main iteration k, the same budget, no train labels), their records under ``arms`` in
  ``summary.json`` and ``arm_comparisons``: the main chain's criterion minus the arm's, per
  teacher, with standard errors.

The RM's held-out accuracy against a teacher is measured on pairs it never saw labelled: every
pair of same-task trajectories in the iteration's exported batches (train and eval) that is not
a train pair of this or an earlier iteration, judged by the teacher's criterion without noise
(ties left out), against the sign of the difference of the RM's mean per-step reward.

The package, by job: ``config`` (the config file and ``SimulationError``), ``client`` (the HTTP
API and the preference export read back), ``measures`` (held-out accuracy, preference, each
criterion per policy set and per policy), ``report`` (``summary.md``, the summary line, the plots)
and ``run`` (``Simulation``, the loop itself).
"""

from dexprefs.simulate.client import Api, ExportedBatch, merge, read_export
from dexprefs.simulate.config import SimulationConfig, SimulationError
from dexprefs.simulate.measures import (
    binomial_p_at_least,
    criterion_by_policy,
    criterion_by_set,
    heldout_accuracy,
    preference_of,
    trajectory_rm_scores,
)
from dexprefs.simulate.report import arm_comparisons, summary_line, summary_markdown, write_plots
from dexprefs.simulate.run import AFTER_RENDERING, FINISHED, Simulation

__all__ = [
    "AFTER_RENDERING",
    "FINISHED",
    "Api",
    "ExportedBatch",
    "Simulation",
    "arm_comparisons",
    "SimulationConfig",
    "SimulationError",
    "criterion_by_policy",
    "criterion_by_set",
    "heldout_accuracy",
    "merge",
    "binomial_p_at_least",
    "preference_of",
    "read_export",
    "summary_line",
    "summary_markdown",
    "trajectory_rm_scores",
    "write_plots",
]
