"""The iteration report (docs/results.md; docs/iterations.md): preference table, success rates, c_HF beside the RM's
score, diversity and labeler agreement, from the rows and ``iteration.results["evaluation"]``.

The API process computes only counts here; what needs torch or sklearn (RM scores, diversity,
t-SNE) is the worker's ``iteration.evaluate`` job (``worker/evaluation.py``), and stays null or
empty until that job has run (``evaluation.analysed``).

Which policies: the iteration's own, and for each of its fine-tuned policies the ``original``
policy at the root of its parent chain (the policy it is compared with). An iteration without
fine-tuned policies (iteration 1) reports its originals alone.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from typing import Any

from sqlalchemy.orm import Session

from server.db.models import (
    FINETUNED_KINDS,
    BatchPurpose,
    Checkpoint,
    Iteration,
    Policy,
    PolicyKind,
    RewardModel,
)
from server.repositories import iterations as repo
from server.repositories import jobs as jobs_repo
from server.schemas.reports import (
    DiversityRow,
    IterationReport,
    LabelCount,
    PolicyConsistency,
    PreferenceShares,
    PreferenceTable,
    ReportEvaluation,
    ReportIteration,
    ReportLabels,
    ReportRewardModel,
    SetConsistency,
    SuccessStats,
    TaskPreference,
    TaskSuccess,
    paper_split,
)
from server.services.errors import NotFound
from server.services.evaluation import EVALUATE_TASK
from server.services.iterations import train_label_progress
from server.services.quality import label_quality

WIN, LOSS, NOT_SURE = 1, -1, 0
KIND_ORDER = {kind.value: i for i, kind in enumerate(PolicyKind)}


def human_preference_score(outcomes: Iterable[int]) -> tuple[float | None, int]:
    """c_HF of a policy (or a policy set) i from its labelled comparisons k against trajectories
    tau_j,k of other policies (docs/results.md; the paper's "Human-like Robot Policies"):

        c_HF = 1/M * sum_k [1(tau_i,k > tau_j,k) - 1(tau_j,k > tau_i,k)]

    ``outcomes``: +1 when i's trajectory was preferred, -1 when the other one was, 0 for Not Sure.
    Not Sure answers are left out of the sum AND of M: M counts decisive comparisons only, so
    c_HF = (wins - losses) / (wins + losses) in [-1, 1]. Returns ``(c_HF, M)``; c_HF is None when
    M = 0.
    """
    wins = losses = 0
    for outcome in outcomes:
        wins += outcome == WIN
        losses += outcome == LOSS
    decisive = wins + losses
    return ((wins - losses) / decisive if decisive else None), decisive


def _outcome(ours_is_a: bool, a: int, b: int, preferred: int | None) -> int:
    if preferred is None:
        return NOT_SURE
    return WIN if preferred == (a if ours_is_a else b) else LOSS


def _comparisons(rows: list[tuple], members: set[int]) -> list[int]:
    """Outcomes, from the side of ``members``, of the labels on pairs with exactly one trajectory
    of theirs (a pair inside the set says nothing about the set)."""
    out = []
    for policy_a, policy_b, a, b, preferred in rows:
        in_a, in_b = policy_a in members, policy_b in members
        if in_a != in_b:
            out.append(_outcome(in_a, a, b, preferred))
    return out


def _shares(policy_rm: int, original: int, not_sure: int) -> dict[str, Any]:
    n = policy_rm + original + not_sure
    if n == 0:
        return {"policy_rm": None, "original": None, "not_sure": None, "labels": 0}
    return {"policy_rm": policy_rm / n, "original": original / n, "not_sure": not_sure / n, "labels": n}


def _stats(values: Iterable[float | None]) -> SuccessStats:
    """Mean and population standard deviation (ddof 0: the seeds are all the policies there are)."""
    known = [float(v) for v in values if v is not None]
    if not known:
        return SuccessStats(mean=None, std=None, seeds=0)
    return SuccessStats(mean=statistics.fmean(known), std=statistics.pstdev(known), seeds=len(known))


def _success_rate(session: Session, policy: Policy) -> float | None:
    checkpoint_id = repo.selected_checkpoint_id(session, policy)
    checkpoint = session.get(Checkpoint, checkpoint_id) if checkpoint_id is not None else None
    return checkpoint.success_rate if checkpoint is not None else None


def _fine_tuning_rm(session: Session, iteration: Iteration, finetuned: list[Policy]) -> RewardModel | None:
    """The RM that fine-tuned the iteration's policies (their ``reward_model_id``), else the
    parent iteration's."""
    for policy in finetuned:
        rm_id = policy.config.get("reward_model_id")
        if rm_id is not None and (row := session.get(RewardModel, int(rm_id))) is not None:
            return row
    return repo.reward_model_of(session, iteration.parent_id) if iteration.parent_id is not None else None


def _reward_model(row: RewardModel | None) -> ReportRewardModel | None:
    if row is None:
        return None
    metrics = row.metrics or {}
    data = metrics.get("data") or {}

    def number(source: dict[str, Any], key: str, cast: type) -> Any:
        value = source.get(key)
        return cast(value) if isinstance(value, int | float) else None

    return ReportRewardModel(
        id=row.id,
        status=row.status,
        val_accuracy=number(metrics, "val_pair_accuracy", float),
        val_loss=number(metrics, "val_loss", float),
        labels=number(data, "labels", int),
        pairs=number(data, "pairs", int),
        windows=number(data, "windows", int),
    )


def _count(in_: int, wanted: int) -> LabelCount:
    return LabelCount.model_validate({"in": in_, "wanted": wanted})


def preference_table(
    session: Session,
    iteration: Iteration,
    finetuned: list[Policy],
    tasks: list[str],
    eval_batch_ids: list[int],
) -> PreferenceTable:
    """Shares of the eval labels preferring the fine-tuned trajectory (Policy+RM), the original one,
    or Not Sure, per task and for seen / unseen tasks and all. The preferred trajectory decides,
    never the side it was shown on. Seen: the fine-tuning RM's iteration chain has labelled train
    pairs of the task."""
    finetuned_ids = {p.id for p in finetuned}
    rm = _fine_tuning_rm(session, iteration, finetuned) if finetuned else None
    chain = repo.chain_ids(session, rm.iteration_id) if rm is not None and rm.iteration_id is not None else []
    seen_tasks = repo.labelled_train_tasks(session, chain)
    counts: dict[str, list[int]] = {}
    for task, policy_a, policy_b, a, b, preferred in repo.eval_label_rows(session, eval_batch_ids):
        if (policy_a in finetuned_ids) == (policy_b in finetuned_ids):
            continue  # not a (fine-tuned, other) pair
        mine = a if policy_a in finetuned_ids else b
        tally = counts.setdefault(task, [0, 0, 0])
        tally[0 if preferred == mine else 2 if preferred is None else 1] += 1
    rows = [*tasks, *sorted(set(counts) - set(tasks))]
    per_task = [
        TaskPreference(
            task=task,
            seen=task in seen_tasks,
            paper=paper_split(task),
            **_shares(*counts.get(task, [0, 0, 0])),
        )
        for task in rows
    ]

    def group(selected: list[str]) -> PreferenceShares:
        sums = [sum(counts.get(t, [0, 0, 0])[i] for t in selected) for i in range(3)]
        return PreferenceShares(**_shares(*sums))

    paper_seen = [t for t in rows if paper_split(t) == "seen"]
    paper_unseen = [t for t in rows if paper_split(t) == "unseen"]

    return PreferenceTable(
        tasks=per_task,
        seen=group([t for t in rows if t in seen_tasks]),
        unseen=group([t for t in rows if t not in seen_tasks]),
        total=group(rows),
        paper_seen=group(paper_seen) if paper_seen else None,
        paper_unseen=group(paper_unseen) if paper_unseen else None,
        reward_model_id=rm.id if rm is not None else None,
    )


def iteration_report(session: Session, iteration_id: int) -> IterationReport:
    iteration = repo.by_id(session, iteration_id)
    if iteration is None:
        raise NotFound(f"iteration {iteration_id} does not exist")
    config = iteration.config or {}
    own = repo.policies_of(session, iteration.id)
    finetuned = [p for p in own if p.kind in FINETUNED_KINDS]
    if finetuned:
        originals = list(
            {root.id: root for root in (repo.root_original(session, p) for p in finetuned)}.values()
        )
    else:
        originals = [p for p in own if p.kind == PolicyKind.original]
    members = list({p.id: p for p in [*own, *originals]}.values())
    tasks = list(config.get("tasks", []))
    tasks += sorted({p.task for p in members} - set(tasks))
    analysis: dict[str, Any] = (iteration.results or {}).get("evaluation") or {}
    policy_scores: dict[str, float] = analysis.get("policy_scores") or {}

    train_count = _count(*train_label_progress(session, iteration))
    eval_batches = repo.batches_of(session, iteration.id, BatchPurpose.eval)
    eval_batch = eval_batches[0] if eval_batches else None
    evaluation = None
    eval_count = None
    if eval_batch is not None:
        eval_count = _count(*repo.label_counts(session, eval_batch.id))
        job = jobs_repo.latest_of_iteration(session, iteration.id, EVALUATE_TASK, iteration.id)
        evaluation = ReportEvaluation(
            batch_id=eval_batch.id,
            size=eval_batch.size,
            job_id=job.id if job is not None else None,
            job_status=job.status.value if job is not None else None,
            reward_model_id=analysis.get("reward_model_id"),
            analysed=bool(analysis.get("finished_at")),
        )

    success = [
        TaskSuccess(
            task=task,
            original=_stats(_success_rate(session, p) for p in originals if p.task == task),
            finetuned=_stats(_success_rate(session, p) for p in finetuned if p.task == task)
            if finetuned
            else None,
        )
        for task in tasks
    ]

    rows = repo.comparison_rows(session, [p.id for p in members])
    ordered = sorted(members, key=lambda p: (tasks.index(p.task), KIND_ORDER[p.kind.value], p.seed, p.id))
    consistency = []
    for policy in ordered:
        c_hf, m = human_preference_score(_comparisons(rows, {policy.id}))
        consistency.append(
            PolicyConsistency(
                policy_id=policy.id,
                task=policy.task,
                kind=policy.kind.value,
                iteration_id=policy.iteration_id,
                c_hf=c_hf,
                comparisons=m,
                rm_score=policy_scores.get(str(policy.id)),
            )
        )
    sets: dict[tuple[str, str], list[Policy]] = {}
    for policy in ordered:
        sets.setdefault((policy.task, policy.kind.value), []).append(policy)
    consistency_sets = []
    for (task, kind), policies in sets.items():
        c_hf, m = human_preference_score(_comparisons(rows, {p.id for p in policies}))
        scores = [policy_scores[str(p.id)] for p in policies if str(p.id) in policy_scores]
        consistency_sets.append(
            SetConsistency(
                task=task,
                kind=kind,
                c_hf=c_hf,
                comparisons=m,
                rm_score=statistics.fmean(scores) if scores else None,
            )
        )

    return IterationReport(
        iteration=ReportIteration(
            id=iteration.id,
            index=iteration.index,
            status=iteration.status,
            phase=iteration.phase,
            parent_id=iteration.parent_id,
            tasks=list(config.get("tasks", [])),
        ),
        reward_model=_reward_model(repo.reward_model_of(session, iteration.id)),
        labels=ReportLabels(train=train_count, eval=eval_count),
        evaluation=evaluation,
        preference=preference_table(session, iteration, finetuned, tasks, [b.id for b in eval_batches]),
        success=success,
        consistency=consistency,
        consistency_sets=consistency_sets,
        diversity=[DiversityRow.model_validate(row) for row in analysis.get("diversity") or []],
        labelers=label_quality(session, iteration.id),
    )
