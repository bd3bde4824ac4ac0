"""The loop itself: ``Simulation`` runs N iterations with the teachers labelling through the API,
measures each one and writes the report folder."""

from __future__ import annotations

import io
import json
import threading
import time
import zipfile
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# The report's functions are called through the package, so that what is patched on
# ``dexprefs.simulate`` (as the tests do) is what the run calls.
from dexprefs import simulate
from dexprefs.simulate.client import Api, ExportedBatch, merge, read_export
from dexprefs.simulate.config import Arm, SimulationConfig, SimulationError
from dexprefs.simulate.measures import (
    criterion_by_policy,
    criterion_by_set,
    heldout_accuracy,
    preference_of,
    trajectory_rm_scores,
)
from dexprefs.teachers import TeacherSpec, TeachStats, create_teacher_account, run_teacher

FINISHED = ("done", "failed", "cancelled")
AFTER_RENDERING = ("labeling", "training_rm", "done")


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

    def _wait(
        self, iteration_id: int, until: Callable[[dict[str, Any]], bool], what: str, title: str
    ) -> dict[str, Any]:
        """Poll the iteration until ``until`` holds; ``title`` (e.g. ``task-only iteration 2``) leads
        each progress line."""
        deadline = time.monotonic() + self.config.iteration_timeout_s
        last = ""
        while True:
            detail = self.api.json("GET", f"/api/v1/iterations/{iteration_id}")
            if detail["status"] in ("failed", "cancelled"):
                raise SimulationError(f"iteration {iteration_id} {detail['status']}: {detail['error']}")
            if until(detail):
                return detail
            active = next((p for p in detail["progress"] if p["state"] == "active"), None)
            line = f"{title} (id {iteration_id}): {detail['phase']}" + (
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
        """``progress.json`` in the report folder: the iteration id of each k (and of each arm's k),
        written right after its POST, so that a rerun after a kill waits on the same iteration
        instead of a new one."""
        return self.out_dir / "progress.json"

    def _progress(self) -> dict[str, dict[int, int]]:
        """``{"": main chain, arm name: that arm}``, each ``{k: iteration id}``."""
        if not self.progress_path.is_file():
            return {}
        try:
            data = json.loads(self.progress_path.read_text())
            chains = {"": data["iterations"]} | dict(data.get("arms", {}))
            return {name: {int(k): int(v) for k, v in ids.items()} for name, ids in chains.items()}
        except (ValueError, KeyError, TypeError, AttributeError):
            raise SimulationError(
                f"{self.progress_path} is not a simulate progress file; remove it or use another --out"
            ) from None

    def _started_iterations(self, arm: Arm | None = None) -> dict[int, int]:
        return self._progress().get(arm.name if arm else "", {})

    def _record_started(self, k: int, iteration_id: int, arm: Arm | None = None) -> None:
        progress = self._progress()
        chain = arm.name if arm else ""
        progress[chain] = progress.get(chain, {}) | {k: iteration_id}

        def ordered(ids: dict[int, int]) -> dict[str, int]:
            return {str(key): v for key, v in sorted(ids.items())}

        data: dict[str, Any] = {"iterations": ordered(progress.pop("", {}))}
        if progress:
            data["arms"] = {name: ordered(ids) for name, ids in sorted(progress.items())}
        self.out_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.progress_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data))
        tmp.replace(self.progress_path)

    def _folder(self, k: int, arm: Arm | None = None) -> Path:
        """``iteration-<k>`` of the main chain, ``arms/<name>/iteration-<k>`` of an arm."""
        return (self.out_dir / "arms" / arm.name if arm else self.out_dir) / f"iteration-{k}"

    def _remember_trained(self, train: ExportedBatch) -> None:
        """Count a train batch's pairs as seen by the RM: held-out accuracy leaves them out."""
        self.trained_pairs |= {frozenset((p["trajectory_a_id"], p["trajectory_b_id"])) for p in train.pairs}

    def _finished_record(self, k: int, iteration_id: int, arm: Arm | None = None) -> dict[str, Any] | None:
        """The summary of iteration k from an earlier run, when it finished for this iteration id."""
        path = self._folder(k, arm) / "summary.json"
        if not path.is_file():
            return None
        record = json.loads(path.read_text())
        return record if record.get("iteration_id") == iteration_id else None

    def iteration_body(
        self, parent_id: int | None, arm: Arm | None = None, reward_model_id: int | None = None
    ) -> dict[str, Any]:
        """The ``POST /api/v1/iterations`` body of an iteration: the config's, from scratch without
        a parent; with one, without ``originals_from`` (pretrained checkpoints start originals
        only); for an arm, under the arm's reward with ``reward_model_id`` and no RM of its own."""
        body = dict(self.config.iteration)
        if parent_id is None:
            return body | {"from_scratch": True}
        body.pop("originals_from", None)
        body["parent_id"] = parent_id
        if arm is not None:
            body |= {"finetune": arm.finetune, "train_rm": False, "reward_model_id": reward_model_id}
        return body

    def run_iteration(
        self,
        k: int,
        parent_id: int | None,
        iteration_id: int | None = None,
        arm: Arm | None = None,
        reward_model_id: int | None = None,
    ) -> tuple[int, dict[str, Any]]:
        """Run iteration k, or with ``iteration_id`` (started by an earlier, killed run) see it through.

        With ``arm``: the arm's iteration k, fine-tuned from ``parent_id`` under the arm's reward
        with the RM ``reward_model_id`` (the one that fine-tunes the main iteration k), no train
        batch and no RM of its own; evaluated and reported like a main iteration."""
        started = time.monotonic()
        title = f"{arm.name} " if arm else ""
        if iteration_id is None:
            body = self.iteration_body(parent_id, arm, reward_model_id)
            iteration_id = int(self.api.json("POST", "/api/v1/iterations", json=body)["id"])
            self._record_started(k, iteration_id, arm)
            self.say(f"{title}iteration {k} of {self.config.iterations}: id {iteration_id}")
        else:
            self.say(f"{title}iteration {k} of {self.config.iterations}: id {iteration_id}, resumed")
        marks: dict[str, float] = {}
        detail = self._wait(
            iteration_id, lambda d: d["phase"] in AFTER_RENDERING, "its trajectories", f"{title}iteration {k}"
        )
        marks["to_labeling_s"] = time.monotonic() - started
        evaluation = None
        if parent_id is not None:
            evaluation = self.api.json(
                "POST", f"/api/v1/iterations/{iteration_id}/evaluate", json=self.config.evaluate
            )
        detail = self._wait(
            iteration_id,
            lambda d: d["status"] == "done",
            "its reward model" if arm is None else "done",
            f"{title}iteration {k}",
        )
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

        folder = self._folder(k, arm)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "report.json").write_text(json.dumps(report, indent=2))
        curves = self.api.http.get(f"/api/v1/reports/{iteration_id}/plots/learning_curves.png")
        if curves.status_code == 200:
            (folder / "learning_curves.png").write_bytes(curves.content)

        batches = []
        for batch_id in _train_batch_ids(detail):  # none for an arm
            train = self._export(batch_id)
            batches.append(train)
            self._remember_trained(train)
        eval_batch = self._export(int(evaluation["batch_id"])) if evaluation else None
        if eval_batch is not None:
            batches.append(eval_batch)
        everything = merge(batches)
        unlabelled = [
            p["pair_id"]
            for p in everything.pairs
            if p["repeat_of_id"] is None and p["labels_count"] < p["labels_wanted"]
        ]
        # An arm trains no RM: the one that fine-tuned it (and the main iteration) judges it.
        rm_id = report["reward_model"]["id"] if report["reward_model"] else reward_model_id
        if rm_id is None:
            raise SimulationError(f"iteration {iteration_id} has no reward model to score its trajectories")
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
            "arm": {"name": arm.name, "finetune": arm.finetune} if arm else None,
            "iteration_id": iteration_id,
            "parent_id": parent_id,
            "wall_clock": {key: round(v, 1) for key, v in marks.items()},
            "jobs_busy_s": _busy_by_kind(detail["jobs"]),
            "labels": report["labels"],
            "pairs": len(everything.pairs),
            "unlabelled_pairs": unlabelled,
            "reward_model": report["reward_model"],
            "scored_by_reward_model_id": rm_id,
            "preference": report["preference"],
            "success": report["success"],
            "consistency_sets": report["consistency_sets"],
            "diversity": report["diversity"],
            "teachers": per_teacher,
        }
        (folder / "summary.json").write_text(json.dumps(record, indent=2))
        return iteration_id, record

    def _run_arm(self, arm: Arm, k: int, parent_id: int, reward_model_id: int) -> tuple[int, dict[str, Any]]:
        """The arm's iteration k: resumed or skipped as a main iteration is after a kill."""
        earlier = self._started_iterations(arm).get(k)
        record = self._finished_record(k, earlier, arm) if earlier is not None else None
        if record is not None and earlier is not None:
            self.say(f"{arm.name} iteration {k} of {self.config.iterations}: id {earlier}, finished earlier")
            return earlier, record
        return self.run_iteration(k, parent_id, earlier, arm=arm, reward_model_id=reward_model_id)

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
        arm_records: dict[str, list[dict[str, Any]]] = {arm.name: [] for arm in self.config.arms}
        arm_heads: dict[str, int] = {}
        main_ids: dict[int, int] = {}
        parent_id = None
        started = self._started_iterations()
        try:
            for k in range(1, self.config.iterations + 1):
                earlier = started.get(k)
                record = self._finished_record(k, earlier) if earlier is not None else None
                if record is not None and earlier is not None:  # (earlier: for the type checker)
                    # Finished before the kill: its train pairs still count as seen by the RM.
                    detail = self.api.json("GET", f"/api/v1/iterations/{earlier}")
                    for batch_id in _train_batch_ids(detail):
                        self._remember_trained(self._export(batch_id))
                    parent_id = earlier
                    self.say(f"iteration {k} of {self.config.iterations}: id {earlier}, finished earlier")
                else:
                    parent_id, record = self.run_iteration(k, parent_id, earlier)
                main_ids[k] = parent_id
                records.append(record)
                self.say(simulate.summary_line(record))
                if k < 2 or not self.config.arms:
                    continue
                # The RM that fine-tuned main iteration k fine-tunes each arm's iteration k.
                rm_id = int(self.api.json("GET", f"/api/v1/iterations/{main_ids[k - 1]}")["reward_model_id"])
                for arm in self.config.arms:
                    arm_parent = arm_heads.get(arm.name, main_ids[1])
                    arm_heads[arm.name], arm_record = self._run_arm(arm, k, arm_parent, rm_id)
                    arm_records[arm.name].append(arm_record)
                    self.say(f"{arm.name}: " + simulate.summary_line(arm_record))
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
            "arms": arm_records,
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
        summary["arm_comparisons"] = simulate.arm_comparisons(summary)
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        (self.out_dir / "summary.md").write_text(simulate.summary_markdown(summary))
        simulate.write_plots(summary, self.out_dir)
        return records


def _busy_by_kind(jobs: list[dict[str, Any]]) -> dict[str, float]:
    from datetime import datetime

    busy: dict[str, float] = defaultdict(float)
    for job in jobs:
        if job["started_at"] and job["finished_at"]:
            seconds = datetime.fromisoformat(job["finished_at"]) - datetime.fromisoformat(job["started_at"])
            busy[job["kind"]] += seconds.total_seconds()
    return {k: round(v, 1) for k, v in busy.items()}


def _train_batch_ids(detail: dict[str, Any]) -> list[int]:
    """The train batches of an iteration's detail, oldest first: a warm-up batch and the batch its
    RM chose are both trained on."""
    return [int(i) for i in detail["train_batch_ids"]]
