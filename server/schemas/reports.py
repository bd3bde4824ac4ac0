from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class LabelerQuality(BaseModel):
    labeler_id: int
    username: str
    labels: int
    median_watch_ms: float | None
    not_sure_rate: float | None
    gold_labels: int
    gold_accuracy: float | None
    """Share of decisive answers on gold pairs that pick the known-better trajectory."""
    repeats: int
    self_consistency: float | None
    """Share of repeat pairs (sides swapped) answered the same way as the first time."""
    shared_labels: int
    agreement: float | None
    """Share of this labeler's answers that match another labeler's answer on the same pair."""
    rm_flip_probability: float | None = None
    """eps_u, the probability that this labeler's answer is flipped, as learned by the reward model
    named in ``labeler_model`` when it was trained with ``rm.labeler_model = "mistake"``; null
    otherwise, or when none of this labeler's labels were in its training split."""
    rm_temperature: float | None = None
    """beta_u, this labeler's inverse temperature (``P = sigmoid(beta_u * delta)``), as learned by the
    reward model named in ``labeler_model`` when trained with ``rm.labeler_model = "temperature"``;
    higher is more decisive, and only ratios between labelers mean anything."""
    rm_labels: int | None = None
    """This labeler's labels in that reward model's training split (what its estimate rests on)."""


class LockedAccount(BaseModel):
    username: str
    locked_until: datetime
    """Too many wrong passwords: logins are refused (429) until then."""


class LabelerModelSource(BaseModel):
    """The reward model whose per-labeler estimates the report shows."""

    reward_model_id: int
    iteration_id: int | None
    labeler_model: str
    """``mistake`` (``rm_flip_probability``) or ``temperature`` (``rm_temperature``)."""


class LabelQualityReport(BaseModel):
    labelers: list[LabelerQuality]
    locked_accounts: list[LockedAccount] = []
    """Accounts locked by the login throttle right now."""
    pairs_with_two_or_more_labels: int
    krippendorff_alpha: float | None
    """Nominal alpha over (a better, b better, not sure) on pairs with at least two labels."""
    labeler_model: LabelerModelSource | None = None
    """The newest ready reward model trained with a labeler model (of the iteration, for an
    iteration's report); null when there is none."""


# --- The iteration report: GET /api/v1/reports/{iteration_id} (server/services/reports.py) ---------
#
# Shares are fractions in [0, 1]; a group without labels has ``labels == 0`` and null shares. Every
# number that needs the worker's analysis (RM scores, diversity) is null / empty until
# ``evaluation.analysed`` is true.


class ReportIteration(BaseModel):
    id: int
    index: int
    status: str
    phase: str | None
    parent_id: int | None
    tasks: list[str]


class ReportRewardModel(BaseModel):
    """The iteration's own reward model (trained on its labels) and its validation numbers."""

    id: int
    status: str
    val_accuracy: float | None
    """Validation accuracy on decisive pairs (``metrics.val_pair_accuracy``)."""
    val_loss: float | None
    """Bradley-Terry loss on the validation windows."""
    labels: int | None
    """Labels it trained on (all train labels so far; ``metrics.data.labels``)."""
    pairs: int | None
    """Distinct labelled pairs with at least one window (``metrics.data.pairs``)."""
    windows: int | None
    """Aligned window pairs built from them (``metrics.data.windows``)."""


class LabelCount(BaseModel):
    """Labels in / wanted over a batch's pairs (repeat pairs excluded). JSON keys ``in`` and ``wanted``."""

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)

    in_: int = Field(alias="in")
    wanted: int


class ReportLabels(BaseModel):
    train: LabelCount
    """The iteration's train batch (before it exists: 0 of ``pairs_per_batch * labels_per_pair``)."""
    eval: LabelCount | None
    """The eval batch of ``POST /api/v1/iterations/{id}/evaluate``; null before it."""


class ReportEvaluation(BaseModel):
    batch_id: int
    size: int
    """Pairs in the eval batch."""
    job_id: int | None
    """The ``iteration.evaluate`` job that scores trajectories with the RM and measures diversity."""
    job_status: str | None
    reward_model_id: int | None
    """The RM that scored the trajectories (the iteration's own when ready, else its parent's)."""
    analysed: bool
    """True once the job wrote ``iteration.results.evaluation``."""


class PreferenceShares(BaseModel):
    """Shares of eval labels: the fine-tuned policy preferred (``policy_rm``: Policy+RM, or in a
    baseline arm its fine-tuned policy) / Original preferred / Not Sure."""

    policy_rm: float | None
    original: float | None
    not_sure: float | None
    labels: int


PAPER_SEEN_TASKS = (
    "ShadowHand", "HandOver", "CatchUnderarm", "CatchOver2Underarm", "CatchAbreast",
    "TwoCatchUnderarm", "PushBlock", "BlockStack", "GraspAndPlace", "LiftUnderarm", "Switch",
    "DoorOpenOutward", "DoorOpenInward", "DoorCloseInward", "Pen", "Scissors", "BottleCap",
)  # fmt: skip
"""The registered tasks among the paper's 17 seen ones, whose labels trained its RM
(``sim.SEEN_TASKS``, listed here because the API process never imports sim; a test checks that
the two agree)."""

PAPER_UNSEEN_TASKS = ("CatchUnderarmPen", "CatchAbreastPen", "TwoCatchAbreast", "GraspAndPlaceEgg")
"""The registered tasks among the paper's 4 unseen ones, kept out of its RM's training
(``sim.UNSEEN_TASKS``)."""


def paper_split(task: str) -> Literal["seen", "unseen"] | None:
    """Where the paper put ``task``: ``seen`` (its RM trained on it), ``unseen``, or None for a
    task outside the paper's 21."""
    return "seen" if task in PAPER_SEEN_TASKS else "unseen" if task in PAPER_UNSEEN_TASKS else None


class TaskPreference(PreferenceShares):
    task: str
    seen: bool
    """True when the RM that fine-tuned the policies was trained on labels of this task."""
    paper: Literal["seen", "unseen"] | None = None
    """The task's place in the paper's split (`paper_split`), beside ``seen``: the paper's unseen
    tasks are those its RM never trained on, so a study that labels an unseen task shows it here."""


class PreferenceTable(BaseModel):
    """The preference table (docs/results.md) over the eval batch (repeat and gold pairs excluded)."""

    tasks: list[TaskPreference]
    seen: PreferenceShares
    unseen: PreferenceShares
    total: PreferenceShares
    paper_seen: PreferenceShares | None = None
    """The tasks of the paper's seen split (``TaskPreference.paper``); null when none is here."""
    paper_unseen: PreferenceShares | None = None
    """The tasks of the paper's unseen split; null when none is here."""
    reward_model_id: int | None = None
    """The fine-tuning RM whose training labels define seen / unseen (null: every task unseen)."""


class SuccessStats(BaseModel):
    """Mean and population std (ddof 0) over seeds of the selected checkpoints' success rates."""

    mean: float | None
    std: float | None
    seeds: int
    """Policies (seeds) with a measured success rate."""


class TaskSuccess(BaseModel):
    task: str
    original: SuccessStats
    finetuned: SuccessStats | None
    """Null for an iteration without RM-fine-tuned policies (iteration 1)."""


class PolicyConsistency(BaseModel):
    """c_HF of one policy beside its RM score (docs/results.md consistency figure)."""

    policy_id: int
    task: str
    kind: str
    iteration_id: int | None
    c_hf: float | None
    """In [-1, 1]: (wins - losses) / decisive comparisons; null without a decisive comparison."""
    comparisons: int
    """M: decisive labels (Not Sure left out) on pairs with one trajectory of this policy."""
    rm_score: float | None
    """Mean over the policy's trajectories of the mean per-step r_HF; null until analysed."""


class SetConsistency(BaseModel):
    """c_HF of a policy set (task, kind): comparisons of its trajectories against any other policy's."""

    task: str
    kind: str
    c_hf: float | None
    comparisons: int
    rm_score: float | None
    """Mean of its policies' RM scores; null until analysed."""


class DiversityRow(BaseModel):
    """Mean pairwise distance between trajectories of different policies of one set (worker/reports/diversity.py)."""

    task: str
    kind: str
    mean_pairwise_distance: float | None
    """Null with fewer than two policies."""
    policies: int
    trajectories: int
    tsne_path: str | None
    """Artifact-store path of the task's t-SNE PNG (both kinds, coloured by policy)."""


class IterationReport(BaseModel):
    iteration: ReportIteration
    reward_model: ReportRewardModel | None
    labels: ReportLabels
    evaluation: ReportEvaluation | None
    preference: PreferenceTable
    success: list[TaskSuccess]
    consistency: list[PolicyConsistency]
    consistency_sets: list[SetConsistency]
    diversity: list[DiversityRow]
    labelers: LabelQualityReport
    """The label-quality report of ``GET /api/v1/reports/labelers`` over this iteration's batches
    (train and eval, repeats included); agreement between labelers is its ``krippendorff_alpha``."""
