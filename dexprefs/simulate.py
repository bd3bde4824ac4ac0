"""``dexprefs simulate``: the whole loop without people, judged by the teachers' hidden criteria.

The command (``dexprefs/cli.py``) starts an API server and Celery workers on the configured
database with ``dexprefs.services.launched`` (or uses a running server); this module creates
synthetic-teacher accounts and runs N iterations end to end through the public HTTP API
only: POST an iteration, let the teachers label its train batch, POST evaluate on every iteration
that fine-tuned with an RM (the teachers label that batch too), wait for the RM and the analysis,
then read the report and the preference export. What it writes to the report folder:

- ``iteration-<k>/report.json``: the server's report (``GET /api/v1/reports/{id}``);
- ``iteration-<k>/learning_curves.png``: the dashboard's plot;
- ``summary.json``: per iteration the labels, the RM's held-out accuracy against each teacher,
  each teacher's preference for Policy+RM vs Original, success rates, each criterion per policy
  set, wall-clock per phase; ``summary.md``: the same as tables;
- ``preference.png``, ``criteria.png``, ``rm_accuracy.png``.

The RM's held-out accuracy against a teacher is measured on pairs it never saw labelled: every
pair of same-task trajectories in the iteration's exported batches (train and eval) that is not
a train pair of this or an earlier iteration, judged by the teacher's criterion without noise
(ties left out), against the sign of the difference of the RM's mean per-step reward.
"""

from __future__ import annotations

import io
import json
import threading
import time
import tomllib
import zipfile
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from dexprefs.teachers import TeacherSpec, TeachStats, create_teacher_account, run_teacher

FINISHED = ("done", "failed", "cancelled")
AFTER_RENDERING = ("labeling", "training_rm", "done")


class SimulationError(Exception):
    """The simulation cannot go on; the message is one readable line."""


@dataclass
class SimulationConfig:
    """The file given to ``dexprefs simulate --config``: JSON or TOML."""

    iteration: dict[str, Any]
    """The body of ``POST /api/v1/iterations`` used for every iteration (parent set by simulate)."""
    teachers: list[str]
    """Teacher specs, as for ``dexprefs teach --teacher``."""
    iterations: int = 2
    evaluate: dict[str, Any] = field(default_factory=dict)
    """The body of ``POST /api/v1/iterations/{id}/evaluate``."""
    iteration_timeout_s: float = 3600.0

    @classmethod
    def load(cls, path: Path) -> SimulationConfig:
        try:
            text = path.read_text()
        except OSError as exc:
            raise SimulationError(f"cannot read {path}: {exc.strerror}") from None
        try:
            data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SimulationError(
                f"{path} is not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: {exc}"
            ) from None
        known = {"iteration", "teachers", "iterations", "evaluate", "iteration_timeout_s"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SimulationError(
                f"{path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}"
            )
        if not isinstance(data.get("iteration"), dict):
            raise SimulationError(f"{path}: 'iteration' (the POST /api/v1/iterations body) is required")
        teachers = data.get("teachers", [])
        if not isinstance(teachers, list) or not all(isinstance(t, str) for t in teachers):
            raise SimulationError(f"{path}: 'teachers' must be a list of teacher specs (strings)")
        return cls(
            iteration=data["iteration"],
            teachers=teachers,
            iterations=int(data.get("iterations", 2)),
            evaluate=dict(data.get("evaluate", {})),
            iteration_timeout_s=float(data.get("iteration_timeout_s", 3600.0)),
        )


class Api:
    """The admin's view of the server: JSON in, JSON out, a readable error otherwise."""

    def __init__(self, base_url: str, token: str) -> None:
        self.http = httpx.Client(base_url=base_url, headers={"Authorization": f"Bearer {token}"}, timeout=120)

    def request(
        self, method: str, path: str, ok: tuple[int, ...] = (200, 201, 202), **kwargs: Any
    ) -> httpx.Response:
        response = self.http.request(method, path, **kwargs)
        if response.status_code not in ok:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise SimulationError(f"{method} {path}: {response.status_code} {str(detail)[:300]}")
        return response

    def json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self.request(method, path, **kwargs).json()

    def close(self) -> None:
        self.http.close()


# --------------------------------------------------------------------------- exported batches


@dataclass
class ExportedBatch:
    """One batch's preference export, read back: rows as dicts, arrays per trajectory id."""

    pairs: list[dict[str, Any]]
    labels: list[dict[str, Any]]
    trajectories: dict[int, dict[str, Any]]
    policies: dict[int, dict[str, Any]]
    arrays: dict[int, dict[str, np.ndarray]]


def read_export(payload: bytes) -> ExportedBatch:
    import pyarrow.parquet as pq

    def table(archive: zipfile.ZipFile, name: str) -> list[dict[str, Any]]:
        return pq.read_table(io.BytesIO(archive.read(name))).to_pylist()

    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        trajectories = {row["trajectory_id"]: row for row in table(archive, "trajectories.parquet")}
        arrays = {}
        for tid, row in trajectories.items():
            with np.load(io.BytesIO(archive.read(row["arrays_file"]))) as npz:
                arrays[tid] = {key: npz[key] for key in npz.files}
        return ExportedBatch(
            pairs=table(archive, "pairs.parquet"),
            labels=table(archive, "labels.parquet"),
            trajectories=trajectories,
            policies={row["policy_id"]: row for row in table(archive, "policies.parquet")},
            arrays=arrays,
        )


def merge(batches: list[ExportedBatch]) -> ExportedBatch:
    merged = ExportedBatch([], [], {}, {}, {})
    for batch in batches:
        merged.pairs += batch.pairs
        merged.labels += batch.labels
        merged.trajectories |= batch.trajectories
        merged.policies |= batch.policies
        merged.arrays |= batch.arrays
    return merged


# --------------------------------------------------------------------------- measurements


def trajectory_rm_scores(model_dir: Path, arrays: dict[int, dict[str, np.ndarray]]) -> dict[int, float]:
    """Mean per-step r_HF of each trajectory under the RM saved in ``model_dir``."""
    from worker.training.rm.export import load_reward_model
    from worker.training.rm.model import step_rewards

    model = load_reward_model(model_dir)
    return {tid: float(step_rewards(model, a["joint_pos"], a["actions"]).mean()) for tid, a in arrays.items()}


def heldout_accuracy(
    trajectories: dict[int, dict[str, Any]],
    criterion_scores: dict[int, float],
    rm_scores: dict[int, float],
    trained_pairs: set[frozenset[int]],
    same_policy: bool | None = None,
) -> tuple[float | None, int]:
    """Fraction of held-out same-task pairs (not in ``trained_pairs``, criterion not tied) where the
    RM's mean score orders the two trajectories as the criterion does; and the number of pairs.

    ``same_policy`` True keeps only pairs of one policy's rollouts (never served as train pairs:
    those are of different policies, ``worker.orchestrator.candidate_pairs``), False only pairs of two policies, None both.
    """
    by_task: dict[str, list[int]] = defaultdict(list)
    for tid, row in trajectories.items():
        by_task[row["task"]].append(tid)
    agree = total = 0
    for ids in by_task.values():
        ids.sort()
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                if frozenset((a, b)) in trained_pairs:
                    continue
                if same_policy is not None and same_policy != (
                    trajectories[a]["policy_id"] == trajectories[b]["policy_id"]
                ):
                    continue
                truth = np.sign(criterion_scores[a] - criterion_scores[b])
                if truth == 0:
                    continue
                total += 1
                agree += int(np.sign(rm_scores[a] - rm_scores[b]) == truth)
    return (agree / total if total else None), total


def preference_of(labels: list[dict[str, Any]], batch: ExportedBatch, labeler: str | None) -> dict[str, Any]:
    """Fractions of eval labels (of one labeler, or all) preferring the fine-tuned trajectory, the
    original, or neither."""
    counts = {"policy_rm": 0, "original": 0, "not_sure": 0}
    for label in labels:
        if labeler is not None and label["labeler"] != labeler:
            continue
        preferred = label["preferred_trajectory_id"]
        if preferred is None:
            counts["not_sure"] += 1
            continue
        kind = batch.policies[batch.trajectories[preferred]["policy_id"]]["kind"]
        counts["policy_rm" if kind == "rm_finetuned" else "original"] += 1
    n = sum(counts.values())
    return {"labels": n, **{k: (v / n if n else None) for k, v in counts.items()}}


def criterion_by_set(batch: ExportedBatch, scores: dict[int, float]) -> list[dict[str, Any]]:
    """Mean and std of a teacher's score per policy set (task, kind, iteration) of the trajectories."""
    groups: dict[tuple[str, str, int | None], list[float]] = defaultdict(list)
    for tid, row in batch.trajectories.items():
        policy = batch.policies.get(row["policy_id"], {})
        groups[(row["task"], policy.get("kind", "?"), policy.get("iteration_id"))].append(scores[tid])
    return [
        {
            "task": task,
            "kind": kind,
            "iteration_id": it,
            "mean": float(np.mean(v)),
            "std": float(np.std(v)),
            "trajectories": len(v),
        }
        for (task, kind, it), v in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or 0))
    ]


def criterion_by_policy(batch: ExportedBatch, scores: dict[int, float]) -> list[dict[str, Any]]:
    """A teacher's score per policy (mean, standard error, trajectories) with its parent, so that
    each fine-tuned policy can be read against the policy it started from."""
    groups: dict[int, list[float]] = defaultdict(list)
    for tid, row in batch.trajectories.items():
        groups[row["policy_id"]].append(scores[tid])
    rows = []
    for policy_id, values in sorted(groups.items()):
        policy = batch.policies.get(policy_id, {})
        rows.append(
            {
                "policy_id": policy_id,
                "parent_id": policy.get("parent_id"),
                "task": policy.get("task"),
                "kind": policy.get("kind", "?"),
                "iteration_id": policy.get("iteration_id"),
                "mean": float(np.mean(values)),
                "sem": float(np.std(values) / np.sqrt(len(values))),
                "trajectories": len(values),
            }
        )
    return rows


# --------------------------------------------------------------------------- the run


@dataclass
class Simulation:
    api: Api
    base_url: str
    config: SimulationConfig
    teachers: list[TeacherSpec]
    teacher_password: str
    out_dir: Path
    say: Callable[[str], None] = print
    stats: dict[str, TeachStats] = field(default_factory=dict)
    trained_pairs: set[frozenset[int]] = field(default_factory=set)

    def _wait(self, iteration_id: int, until: Callable[[dict[str, Any]], bool], what: str) -> dict[str, Any]:
        deadline = time.monotonic() + self.config.iteration_timeout_s
        last = ""
        while True:
            detail = self.api.json("GET", f"/api/v1/iterations/{iteration_id}")
            if detail["status"] in ("failed", "cancelled"):
                raise SimulationError(f"iteration {iteration_id} {detail['status']}: {detail['error']}")
            if until(detail):
                return detail
            active = next((p for p in detail["progress"] if p["state"] == "active"), None)
            line = f"iteration {iteration_id}: {detail['phase']}" + (
                f" {active['current']}/{active['total']}" if active else ""
            )
            labels = sum(s.posted for s in self.stats.values())
            line += f" · {labels} labels"
            if line != last:
                self.say(line)
                last = line
            if time.monotonic() > deadline:
                raise SimulationError(
                    f"iteration {iteration_id} still {detail['phase']} after waiting for {what}"
                )
            time.sleep(1.0)

    def _export(self, batch_id: int) -> ExportedBatch:
        return read_export(
            self.api.request("GET", "/api/v1/exports/preferences", params={"batch": batch_id}).content
        )

    def _reward_model_dir(self, reward_model_id: int) -> Path:
        target = self.out_dir / "reward-models"
        payload = self.api.request("GET", f"/api/v1/reward-models/{reward_model_id}/download").content
        with zipfile.ZipFile(io.BytesIO(payload)) as archive:
            archive.extractall(target)
        return target / f"reward-model-{reward_model_id}"

    @property
    def progress_path(self) -> Path:
        """``progress.json`` in the report folder: the iteration id of each k, written right after
        its POST, so that a rerun after a kill waits on the same iteration instead of a new one."""
        return self.out_dir / "progress.json"

    def _started_iterations(self) -> dict[int, int]:
        if not self.progress_path.is_file():
            return {}
        try:
            data = json.loads(self.progress_path.read_text())
            return {int(k): int(v) for k, v in data["iterations"].items()}
        except (ValueError, KeyError, TypeError, AttributeError):
            raise SimulationError(
                f"{self.progress_path} is not a simulate progress file; remove it or use another --out"
            ) from None

    def _record_started(self, k: int, iteration_id: int) -> None:
        started = self._started_iterations() | {k: iteration_id}
        self.out_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.progress_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"iterations": {str(key): v for key, v in sorted(started.items())}}))
        tmp.replace(self.progress_path)

    def _remember_trained(self, train: ExportedBatch) -> None:
        """Count a train batch's pairs as seen by the RM: held-out accuracy leaves them out."""
        self.trained_pairs |= {frozenset((p["trajectory_a_id"], p["trajectory_b_id"])) for p in train.pairs}

    def _finished_record(self, k: int, iteration_id: int) -> dict[str, Any] | None:
        """The summary of iteration k from an earlier run, when it finished for this iteration id."""
        path = self.out_dir / f"iteration-{k}" / "summary.json"
        if not path.is_file():
            return None
        record = json.loads(path.read_text())
        return record if record.get("iteration_id") == iteration_id else None

    def run_iteration(
        self, k: int, parent_id: int | None, iteration_id: int | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Run iteration k, or with ``iteration_id`` (started by an earlier, killed run) see it through."""
        started = time.monotonic()
        if iteration_id is None:
            body = dict(self.config.iteration)
            body |= {"parent_id": parent_id} if parent_id is not None else {"from_scratch": True}
            iteration_id = int(self.api.json("POST", "/api/v1/iterations", json=body)["id"])
            self._record_started(k, iteration_id)
            self.say(f"iteration {k} of {self.config.iterations}: id {iteration_id}")
        else:
            self.say(f"iteration {k} of {self.config.iterations}: id {iteration_id}, resumed")
        marks: dict[str, float] = {}
        detail = self._wait(iteration_id, lambda d: d["phase"] in AFTER_RENDERING, "its trajectories")
        marks["to_labeling_s"] = time.monotonic() - started
        evaluation = None
        if parent_id is not None:
            evaluation = self.api.json(
                "POST", f"/api/v1/iterations/{iteration_id}/evaluate", json=self.config.evaluate
            )
        detail = self._wait(iteration_id, lambda d: d["status"] == "done", "its reward model")
        marks["to_done_s"] = time.monotonic() - started
        while True:
            report = self.api.json("GET", f"/api/v1/reports/{iteration_id}")
            ev = report["labels"]["eval"]
            if evaluation is None or (report["evaluation"]["analysed"] and ev and ev["in"] >= ev["wanted"]):
                break
            if report["evaluation"]["job_status"] in ("failed", "cancelled"):
                raise SimulationError(
                    f"the evaluation analysis of iteration {iteration_id} {report['evaluation']['job_status']}"
                )
            if time.monotonic() - started > self.config.iteration_timeout_s:
                raise SimulationError(
                    f"iteration {iteration_id}: evaluation not labelled and analysed in time"
                )
            time.sleep(1.0)
        marks["to_evaluated_s"] = time.monotonic() - started

        folder = self.out_dir / f"iteration-{k}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "report.json").write_text(json.dumps(report, indent=2))
        curves = self.api.http.get(f"/api/v1/reports/{iteration_id}/plots/learning_curves.png")
        if curves.status_code == 200:
            (folder / "learning_curves.png").write_bytes(curves.content)

        train = self._export(int(detail["batch_id"]))
        batches = [train]
        eval_batch = self._export(int(evaluation["batch_id"])) if evaluation else None
        if eval_batch is not None:
            batches.append(eval_batch)
        everything = merge(batches)
        self._remember_trained(train)
        unlabelled = [
            p["pair_id"]
            for p in everything.pairs
            if p["repeat_of_id"] is None and p["labels_count"] < p["labels_wanted"]
        ]
        rm_id = report["reward_model"]["id"]
        rm_scores = trajectory_rm_scores(self._reward_model_dir(rm_id), everything.arrays)
        per_teacher: dict[str, Any] = {}
        for spec in self.teachers:
            teacher = spec.teacher
            noiseless = {tid: teacher.score(a) for tid, a in everything.arrays.items()}
            args = (everything.trajectories, noiseless, rm_scores, self.trained_pairs)
            accuracy, n_pairs = heldout_accuracy(*args)
            within, n_within = heldout_accuracy(*args, same_policy=True)
            across, n_across = heldout_accuracy(*args, same_policy=False)
            per_teacher[spec.name] = {
                "criterion": teacher.criterion,
                "noise": "+".join(teacher.noise_models),
                "rm_heldout_accuracy": accuracy,
                "rm_heldout_pairs": n_pairs,
                "rm_heldout_within_policy": {"accuracy": within, "pairs": n_within},
                "rm_heldout_across_policies": {"accuracy": across, "pairs": n_across},
                "criterion_by_set": criterion_by_set(everything, noiseless),
                "criterion_by_policy": criterion_by_policy(everything, noiseless),
                "preference": preference_of(eval_batch.labels, everything, spec.name) if eval_batch else None,
                "labels_posted": self.stats[spec.name].posted if spec.name in self.stats else None,
            }
        record = {
            "k": k,
            "iteration_id": iteration_id,
            "parent_id": parent_id,
            "wall_clock": {key: round(v, 1) for key, v in marks.items()},
            "jobs_busy_s": _busy_by_kind(detail["jobs"]),
            "labels": report["labels"],
            "pairs": len(everything.pairs),
            "unlabelled_pairs": unlabelled,
            "reward_model": report["reward_model"],
            "preference": report["preference"],
            "success": report["success"],
            "teachers": per_teacher,
        }
        (folder / "summary.json").write_text(json.dumps(record, indent=2))
        return iteration_id, record

    def run(self) -> list[dict[str, Any]]:
        admin_token = self.api.http.headers["Authorization"].removeprefix("Bearer ")
        for spec in self.teachers:
            create_teacher_account(self.base_url, admin_token, spec.name, self.teacher_password, spec.teacher)
        stop = threading.Event()
        threads = []
        for spec in self.teachers:
            self.stats[spec.name] = TeachStats(spec.name, spec.teacher)
            thread = threading.Thread(
                target=run_teacher,
                args=(self.base_url, spec.name, self.teacher_password, spec.teacher),
                kwargs={
                    "stop": stop,
                    "until_empty": False,
                    "poll_seconds": 0.5,
                    "stats": self.stats[spec.name],
                },
                daemon=True,
                name=f"teacher-{spec.name}",
            )
            thread.start()
            threads.append(thread)
        records: list[dict[str, Any]] = []
        parent_id = None
        started = self._started_iterations()
        try:
            for k in range(1, self.config.iterations + 1):
                earlier = started.get(k)
                record = self._finished_record(k, earlier) if earlier is not None else None
                if record is not None and earlier is not None:  # (earlier: for the type checker)
                    # Finished before the kill: its train pairs still count as seen by the RM.
                    detail = self.api.json("GET", f"/api/v1/iterations/{earlier}")
                    self._remember_trained(self._export(int(detail["batch_id"])))
                    parent_id = earlier
                    self.say(f"iteration {k} of {self.config.iterations}: id {earlier}, finished earlier")
                else:
                    parent_id, record = self.run_iteration(k, parent_id, earlier)
                records.append(record)
                self.say(summary_line(record))
        finally:
            stop.set()
            for thread in threads:
                thread.join(30)
        summary = {
            "config": {
                "iteration": self.config.iteration,
                "teachers": self.config.teachers,
                "evaluate": self.config.evaluate,
            },
            "iterations": records,
            "teachers": {
                name: {
                    "labels": s.labels,
                    "skipped": s.skipped,
                    "conflicts": s.conflicts,
                    "errors": s.errors,
                    "last_error": s.last_error,
                }
                for name, s in self.stats.items()
            },
        }
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        (self.out_dir / "summary.md").write_text(summary_markdown(summary))
        write_plots(summary, self.out_dir)
        return records


def _busy_by_kind(jobs: list[dict[str, Any]]) -> dict[str, float]:
    from datetime import datetime

    busy: dict[str, float] = defaultdict(float)
    for job in jobs:
        if job["started_at"] and job["finished_at"]:
            seconds = datetime.fromisoformat(job["finished_at"]) - datetime.fromisoformat(job["started_at"])
            busy[job["kind"]] += seconds.total_seconds()
    return {k: round(v, 1) for k, v in busy.items()}


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def summary_line(record: dict[str, Any]) -> str:
    parts = [f"iteration {record['k']} done in {record['wall_clock']['to_evaluated_s']:.0f} s"]
    for name, t in record["teachers"].items():
        within = t["rm_heldout_within_policy"]
        parts.append(
            f"{name}: RM held-out {_pct(t['rm_heldout_accuracy'])} on {t['rm_heldout_pairs']} pairs"
            f" ({_pct(within['accuracy'])} of {within['pairs']} within one policy)"
        )
        if t["preference"]:
            p = t["preference"]
            parts.append(
                f"Policy+RM {_pct(p['policy_rm'])} / Original {_pct(p['original'])} / Not Sure {_pct(p['not_sure'])}"
            )
    return " · ".join(parts)


def _mean_std(s: dict[str, Any] | None) -> str:
    return "–" if not s or s["mean"] is None else f"{s['mean']:.2f} ± {s['std']:.2f} ({s['seeds']})"


def summary_markdown(summary: dict[str, Any]) -> str:
    lines = ["# Simulation summary", ""]
    lines += ["## Reward model held-out accuracy against each teacher's criterion (no noise)", ""]
    names = list(summary["teachers"])
    lines += [
        "| iteration | RM | labels (train) | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for r in summary["iterations"]:
        rm = r["reward_model"] or {}
        cells = [
            f"{_pct(r['teachers'][n]['rm_heldout_accuracy'])} ({r['teachers'][n]['rm_heldout_pairs']} pairs)"
            for n in names
        ]
        lines.append(
            f"| {r['k']} | {rm.get('id')} (val {_pct(rm.get('val_accuracy'))}) | {r['labels']['train']['in']} | "
            + " | ".join(cells)
            + " |"
        )
    lines += ["", "## Preference, Policy+RM vs Original (eval batch, all teachers)", ""]
    lines += [
        "| iteration | task | seen | Policy+RM | Original | Not Sure | labels |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        pref = r["preference"]
        if not r["labels"]["eval"]:
            continue
        for row in pref["tasks"]:
            lines.append(
                f"| {r['k']} | {row['task']} | {row['seen']} | {_pct(row['policy_rm'])} | {_pct(row['original'])} | {_pct(row['not_sure'])} | {row['labels']} |"
            )
        for group in ("seen", "unseen", "total"):
            g = pref[group]
            if g["labels"]:
                lines.append(
                    f"| {r['k']} | **{group}** | | {_pct(g['policy_rm'])} | {_pct(g['original'])} | {_pct(g['not_sure'])} | {g['labels']} |"
                )
    lines += ["", "## Success rate (mean ± std over seeds)", ""]
    lines += ["| iteration | task | original | fine-tuned |", "|---|---|---|---|"]
    for r in summary["iterations"]:
        for row in r["success"]:
            o, f = row["original"], row["finetuned"]
            lines.append(f"| {r['k']} | {row['task']} | {_mean_std(o)} | {_mean_std(f)} |")
    lines += ["", "## Each teacher's criterion per policy set (higher = more human-like to that teacher)", ""]
    lines += [
        "| iteration | teacher | criterion | task | set | mean ± std | trajectories |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        for name, t in r["teachers"].items():
            for row in t["criterion_by_set"]:
                lines.append(
                    f"| {r['k']} | {name} | {t['criterion']} | {row['task']} | {row['kind']} (it. {row['iteration_id']}) | "
                    f"{row['mean']:.4g} ± {row['std']:.2g} | {row['trajectories']} |"
                )
    lines += ["", "## Fine-tuned policies against the policy each started from", ""]
    lines += [
        "| iteration | teacher | task | policy | parent | parent's criterion | criterion (± s.e.) | change |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        for name, t in r["teachers"].items():
            by_id = {row["policy_id"]: row for row in t["criterion_by_policy"]}
            for row in by_id.values():
                parent = by_id.get(row["parent_id"])
                if parent is None:
                    continue
                lines.append(
                    f"| {r['k']} | {name} | {row['task']} | {row['policy_id']} ({row['kind']}) | {parent['policy_id']} | "
                    f"{parent['mean']:.4g} ± {parent['sem']:.2g} | {row['mean']:.4g} ± {row['sem']:.2g} | "
                    f"{row['mean'] - parent['mean']:+.3g} |"
                )
    lines += [
        "",
        "## Wall clock (s)",
        "",
        "| iteration | to labeling | to done | to evaluated | busy per job kind |",
        "|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        w = r["wall_clock"]
        lines.append(
            f"| {r['k']} | {w['to_labeling_s']} | {w['to_done_s']} | {w['to_evaluated_s']} | {r['jobs_busy_s']} |"
        )
    return "\n".join(lines) + "\n"


def write_plots(summary: dict[str, Any], out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = summary["iterations"]
    names = list(summary["teachers"])
    ks = [r["k"] for r in records]

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for name in names:
        ax.plot(ks, [r["teachers"][name]["rm_heldout_accuracy"] for r in records], marker="o", label=name)
    ax.axhline(0.5, color="grey", lw=0.8, ls=":")
    ax.set(
        xlabel="iteration", ylabel="held-out accuracy", ylim=(0, 1), title="RM vs each teacher's criterion"
    )
    ax.set_xticks(ks)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "rm_accuracy.png", dpi=110)
    plt.close(fig)

    evaluated = [r for r in records if r["labels"]["eval"]]
    if evaluated:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        bottoms = np.zeros(len(evaluated))
        for key, colour in (("policy_rm", "#2b8a3e"), ("original", "#c92a2a"), ("not_sure", "#adb5bd")):
            values = np.array([r["preference"]["total"][key] or 0.0 for r in evaluated])
            ax.bar(
                [str(r["k"]) for r in evaluated],
                values,
                bottom=bottoms,
                color=colour,
                label=key.replace("_", " "),
            )
            bottoms += values
        ax.set(
            xlabel="iteration", ylabel="fraction of eval labels", ylim=(0, 1), title="Policy+RM vs Original"
        )
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / "preference.png", dpi=110)
        plt.close(fig)

    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        series: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for r in records:
            for row in r["teachers"][name]["criterion_by_set"]:
                series[f"{row['task']} {row['kind']}"].append((r["k"], row["mean"]))
        for label, points in sorted(series.items()):
            ax.plot(*zip(*points, strict=True), marker="o", label=label)
        ax.set(xlabel="iteration", title=f"{name}: {records[0]['teachers'][name]['criterion']}")
        ax.set_xticks(ks)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "criteria.png", dpi=110)
    plt.close(fig)
