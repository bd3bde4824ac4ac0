"""Label quality: gold accuracy, self-consistency on repeats, agreement between labelers, and the
per-labeler estimates of the newest reward model trained with a labeler model."""

from __future__ import annotations

import statistics
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from server.db.base import utcnow
from server.db.models import Choice
from server.repositories import labels as labels_repo
from server.repositories import login_throttle as throttle_repo
from server.repositories import reward_models as reward_models_repo
from server.schemas.reports import LabelerModelSource, LabelerQuality, LabelQualityReport, LockedAccount

A_BETTER, B_BETTER, NOT_SURE = 0, 1, 2


def _outcome(choice: Choice, preferred: int | None, trajectory_a_id: int) -> int:
    if choice == Choice.not_sure or preferred is None:
        return NOT_SURE
    return A_BETTER if preferred == trajectory_a_id else B_BETTER


@dataclass
class _Tally:
    username: str
    watch: list[int] = field(default_factory=list)
    labels: int = 0
    not_sure: int = 0
    gold: int = 0
    gold_decisive: int = 0
    gold_correct: int = 0
    repeats: int = 0
    consistent: int = 0
    shared: int = 0
    agreed: int = 0


def krippendorff_alpha(outcomes_per_pair: list[list[int]]) -> float | None:
    """Nominal Krippendorff's alpha (``krippendorff`` package) from the answers per pair."""
    import krippendorff

    units = [o for o in outcomes_per_pair if len(o) >= 2]
    if not units:
        return None
    counts = np.zeros((len(units), 3))
    for row, outcomes in enumerate(units):
        for outcome in outcomes:
            counts[row, outcome] += 1
    if np.count_nonzero(counts.sum(axis=0)) < 2:
        return 1.0  # everyone gave the same single answer: perfect agreement, alpha is undefined
    return float(krippendorff.alpha(value_counts=counts, level_of_measurement="nominal"))


@dataclass(frozen=True)
class _Estimate:
    flip_probability: float | None
    temperature: float | None
    labels: int | None


def _labeler_estimates(metrics: dict[str, Any]) -> dict[int, _Estimate]:
    """Labeler id -> its estimate, from the ``labeler_model`` entry of an RM's metrics (written by
    the worker: ``{"model", "parameter", "labelers": [{"labeler_id", "labels", <parameter>}]}``)."""
    estimates = metrics[reward_models_repo.LABELER_ESTIMATES_KEY]
    parameter = estimates.get("parameter")
    out: dict[int, _Estimate] = {}
    for row in estimates.get("labelers", []):
        labeler_id, value, labels = row.get("labeler_id"), row.get(parameter), row.get("labels")
        if not isinstance(labeler_id, int) or not isinstance(value, int | float):
            continue  # labels of no known labeler, or a non-finite value that JSON held as null
        out[labeler_id] = _Estimate(
            flip_probability=float(value) if parameter == "eps" else None,
            temperature=float(value) if parameter == "beta" else None,
            labels=labels if isinstance(labels, int) else None,
        )
    return out


def label_quality(session: Session, iteration_id: int | None = None) -> LabelQualityReport:
    """Per-labeler quality and agreement over all labels, or over one iteration's batches."""
    rows = labels_repo.quality_rows(session, iteration_id)
    tallies: dict[int, _Tally] = {}
    first_answer: dict[tuple[int, int], int] = {}  # (labeler, pair) -> outcome, originals only
    by_pair: dict[int, list[tuple[int, int]]] = defaultdict(list)  # pair -> [(labeler, outcome)]
    repeats: list[tuple[int, int, int]] = []  # (labeler, original pair, outcome)

    for labeler_id, username, pair_id, repeat_of, gold, a_id, choice, preferred, watch in rows:
        tally = tallies.setdefault(labeler_id, _Tally(username))
        outcome = _outcome(choice, preferred, a_id)
        tally.labels += 1
        tally.not_sure += outcome == NOT_SURE
        if watch is not None:
            tally.watch.append(watch)
        if gold is not None:
            tally.gold += 1
            if outcome != NOT_SURE:
                tally.gold_decisive += 1
                tally.gold_correct += preferred == gold
        if repeat_of is not None:
            repeats.append((labeler_id, repeat_of, outcome))
        else:
            first_answer[(labeler_id, pair_id)] = outcome
            by_pair[pair_id].append((labeler_id, outcome))

    for labeler_id, original, outcome in repeats:
        before = first_answer.get((labeler_id, original))
        if before is not None:
            tallies[labeler_id].repeats += 1
            tallies[labeler_id].consistent += before == outcome

    for answers in by_pair.values():
        if len(answers) < 2:
            continue
        for labeler_id, outcome in answers:
            others = [o for other, o in answers if other != labeler_id]
            tallies[labeler_id].shared += len(others)
            tallies[labeler_id].agreed += sum(o == outcome for o in others)

    def rate(part: int, whole: int) -> float | None:
        return part / whole if whole else None

    rm = reward_models_repo.latest_with_labeler_estimates(session, iteration_id)
    estimates = _labeler_estimates(rm.metrics) if rm is not None else {}
    none = _Estimate(None, None, None)

    labelers = [
        LabelerQuality(
            labeler_id=labeler_id,
            username=t.username,
            labels=t.labels,
            median_watch_ms=statistics.median(t.watch) if t.watch else None,
            not_sure_rate=rate(t.not_sure, t.labels),
            gold_labels=t.gold,
            gold_accuracy=rate(t.gold_correct, t.gold_decisive),
            repeats=t.repeats,
            self_consistency=rate(t.consistent, t.repeats),
            shared_labels=t.shared,
            agreement=rate(t.agreed, t.shared),
            rm_flip_probability=estimates.get(labeler_id, none).flip_probability,
            rm_temperature=estimates.get(labeler_id, none).temperature,
            rm_labels=estimates.get(labeler_id, none).labels,
        )
        for labeler_id, t in sorted(tallies.items())
    ]
    multi = [[o for _, o in answers] for answers in by_pair.values() if len(answers) >= 2]
    locked = throttle_repo.locked_usernames(session, utcnow())
    return LabelQualityReport(
        labelers=labelers,
        locked_accounts=[
            LockedAccount(username=name, locked_until=until) for name, until in sorted(locked.items())
        ],
        pairs_with_two_or_more_labels=len(multi),
        krippendorff_alpha=krippendorff_alpha(multi),
        labeler_model=None
        if rm is None
        else LabelerModelSource(
            reward_model_id=rm.id,
            iteration_id=rm.iteration_id,
            labeler_model=str(rm.metrics[reward_models_repo.LABELER_ESTIMATES_KEY].get("model")),
        ),
    )
