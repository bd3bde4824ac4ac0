"""The measurements of ``dexprefs simulate`` on hand-made rows, and its config errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dexprefs.simulate import (
    ExportedBatch,
    SimulationConfig,
    SimulationError,
    criterion_by_policy,
    criterion_by_set,
    heldout_accuracy,
    preference_of,
)


def _trajectories() -> dict[int, dict]:
    return {
        1: {"task": "A", "policy_id": 10},
        2: {"task": "A", "policy_id": 10},
        3: {"task": "A", "policy_id": 11},
        4: {"task": "B", "policy_id": 12},
        5: {"task": "B", "policy_id": 13},
    }


def test_heldout_accuracy_skips_trained_pairs_ties_and_other_tasks() -> None:
    criterion = {1: 0.0, 2: 1.0, 3: 2.0, 4: 5.0, 5: 5.0}
    rm = {1: 0.1, 2: 0.3, 3: 0.2, 4: 0.0, 5: 9.0}
    # Task A pairs: (1,2) agree, (1,3) agree, (2,3) disagree; (1,2) was trained on; B is a tie.
    accuracy, pairs = heldout_accuracy(_trajectories(), criterion, rm, {frozenset((1, 2))})
    assert pairs == 2 and accuracy == pytest.approx(0.5)
    accuracy, pairs = heldout_accuracy(_trajectories(), criterion, rm, set())
    assert pairs == 3 and accuracy == pytest.approx(2 / 3)
    assert heldout_accuracy({}, {}, {}, set()) == (None, 0)


def test_heldout_accuracy_splits_pairs_within_one_policy_from_pairs_across_policies() -> None:
    criterion = {1: 0.0, 2: 1.0, 3: 2.0, 4: 5.0, 5: 5.0}
    rm = {1: 0.1, 2: 0.3, 3: 0.2, 4: 0.0, 5: 9.0}
    # Task A: (1,2) is within policy 10 and agrees; (1,3) agrees and (2,3) disagrees, across policies.
    assert heldout_accuracy(_trajectories(), criterion, rm, set(), same_policy=True) == (1.0, 1)
    accuracy, pairs = heldout_accuracy(_trajectories(), criterion, rm, set(), same_policy=False)
    assert pairs == 2 and accuracy == pytest.approx(0.5)
    # The trained pair is left out of the split too.
    assert heldout_accuracy(_trajectories(), criterion, rm, {frozenset((1, 2))}, same_policy=True) == (
        None,
        0,
    )


def _batch() -> ExportedBatch:
    policies = {
        10: {"kind": "rm_finetuned", "iteration_id": 2},
        11: {"kind": "original", "iteration_id": 1},
        12: {"kind": "rm_finetuned", "iteration_id": 2},
        13: {"kind": "original", "iteration_id": 1},
    }
    return ExportedBatch(pairs=[], labels=[], trajectories=_trajectories(), policies=policies, arrays={})


def test_preference_resolves_the_preferred_trajectory_not_the_side() -> None:
    labels = [
        {"labeler": "t1", "preferred_trajectory_id": 1},  # fine-tuned
        {"labeler": "t1", "preferred_trajectory_id": 3},  # original
        {"labeler": "t1", "preferred_trajectory_id": 4},  # fine-tuned
        {"labeler": "t1", "preferred_trajectory_id": None},
        {"labeler": "t2", "preferred_trajectory_id": 5},
    ]
    mine = preference_of(labels, _batch(), "t1")
    assert mine == {"labels": 4, "policy_rm": 0.5, "original": 0.25, "not_sure": 0.25}
    everyone = preference_of(labels, _batch(), None)
    assert everyone["labels"] == 5 and everyone["original"] == pytest.approx(0.4)
    assert preference_of([], _batch(), None) == {
        "labels": 0,
        "policy_rm": None,
        "original": None,
        "not_sure": None,
    }


def test_criterion_by_set_groups_by_task_kind_and_iteration() -> None:
    rows = criterion_by_set(_batch(), {1: 1.0, 2: 3.0, 3: -1.0, 4: 0.5, 5: 0.25})
    by_key = {(r["task"], r["kind"]): r for r in rows}
    assert by_key[("A", "rm_finetuned")] == {
        "task": "A", "kind": "rm_finetuned", "iteration_id": 2, "mean": 2.0, "std": 1.0, "trajectories": 2,
    }  # fmt: skip
    assert by_key[("A", "original")]["mean"] == -1.0 and by_key[("B", "original")]["trajectories"] == 1


def test_criterion_by_policy_gives_each_policy_with_its_parent() -> None:
    batch = _batch()
    batch.policies[10] |= {"parent_id": 11, "task": "A"}
    batch.policies[11] |= {"parent_id": None, "task": "A"}
    rows = {r["policy_id"]: r for r in criterion_by_policy(batch, {1: 1.0, 2: 3.0, 3: -1.0, 4: 0.5, 5: 0.25})}
    assert set(rows) == {10, 11, 12, 13}
    assert rows[10]["parent_id"] == 11 and rows[10]["kind"] == "rm_finetuned" and rows[10]["task"] == "A"
    assert rows[10]["mean"] == 2.0 and rows[10]["trajectories"] == 2
    assert rows[10]["sem"] == pytest.approx(1.0 / np.sqrt(2))  # std 1 over 2 trajectories
    assert rows[11]["mean"] == -1.0 and rows[11]["sem"] == 0.0 and rows[11]["parent_id"] is None


def test_config_errors_are_one_readable_line(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SimulationError, match="is not valid JSON"):
        SimulationConfig.load(bad)
    bad.write_text(json.dumps({"iteration": {}, "teachrs": []}))
    with pytest.raises(SimulationError, match="unknown key\\(s\\) teachrs"):
        SimulationConfig.load(bad)
    bad.write_text(json.dumps({"teachers": ["name=t"]}))
    with pytest.raises(SimulationError, match="'iteration'"):
        SimulationConfig.load(bad)
    good = tmp_path / "good.toml"
    good.write_text(
        'iterations = 3\nteachers = ["name=t1,criterion=jerk"]\n[iteration]\ntasks = ["HandOver"]\n'
    )
    config = SimulationConfig.load(good)
    assert (
        config.iterations == 3
        and config.iteration == {"tasks": ["HandOver"]}
        and config.teachers == ["name=t1,criterion=jerk"]
    )


def test_cli_refuses_a_bad_teacher_spec_with_exit_code_2(tmp_path) -> None:
    from dexprefs.cli import app

    config = tmp_path / "sim.json"
    config.write_text(json.dumps({"iteration": {"tasks": ["HandOver"]}, "teachers": ["criterion=jerk"]}))
    result = CliRunner().invoke(app, ["simulate", "--config", str(config), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "error:" in result.output and len(result.output.strip().splitlines()) == 1
    config.write_text(json.dumps({"iteration": {"tasks": ["HandOver"]}, "teachers": []}))
    result = CliRunner().invoke(app, ["simulate", "--config", str(config)])
    assert result.exit_code == 2 and "at least one teacher" in result.output


class _FakeApi:
    """Answers the two calls a resumed run makes for an iteration finished before the kill."""

    def __init__(self, batch_id: int) -> None:
        self.batch_id = batch_id
        self.calls: list[tuple[str, str]] = []
        self.http = type("Http", (), {"headers": {"Authorization": "Bearer t"}})()

    def json(self, method: str, path: str, **_: object) -> dict[str, object]:
        self.calls.append((method, path))
        if method == "POST":
            raise AssertionError("a resumed run must not start a new iteration")
        return {"batch_id": self.batch_id}


def test_a_rerun_waits_on_the_iterations_a_killed_run_started(tmp_path, monkeypatch) -> None:
    from dexprefs.simulate import Simulation, SimulationConfig, SimulationError

    config = SimulationConfig(iteration={"tasks": ["HandOver"]}, teachers=[], iterations=3)
    sim = Simulation(_FakeApi(batch_id=7), "http://x", config, [], "pw", tmp_path, say=lambda _: None)
    assert sim._started_iterations() == {}
    sim._record_started(1, 11)
    sim._record_started(2, 12)
    assert sim._started_iterations() == {1: 11, 2: 12}
    # Iteration 1 finished (its summary names id 11); iteration 2 was running at the kill.
    (tmp_path / "iteration-1").mkdir()
    (tmp_path / "iteration-1" / "summary.json").write_text(json.dumps({"k": 1, "iteration_id": 11}))
    assert sim._finished_record(1, 11) == {"k": 1, "iteration_id": 11}
    assert sim._finished_record(1, 99) is None  # a summary of another database's iteration
    assert sim._finished_record(2, 12) is None

    resumed: list[tuple[int, int | None, int | None]] = []

    def run_iteration(k: int, parent_id: int | None, iteration_id: int | None = None):
        resumed.append((k, parent_id, iteration_id))
        return (iteration_id or 100 + k), {"k": k, "iteration_id": iteration_id or 100 + k}

    monkeypatch.setattr(sim, "run_iteration", run_iteration)
    monkeypatch.setattr(
        sim,
        "_export",
        lambda batch_id: type("B", (), {"pairs": [{"trajectory_a_id": 1, "trajectory_b_id": 2}]})(),
    )
    for helper in ("write_plots", "summary_line", "summary_markdown"):  # they read full records
        monkeypatch.setattr(f"dexprefs.simulate.{helper}", lambda *args: "")
    records = sim.run()
    # 1 is read back, 2 is waited on under its old id with 1 as parent, 3 is started anew.
    assert resumed == [(2, 11, 12), (3, 12, None)]
    assert [r["k"] for r in records] == [1, 2, 3]
    assert sim.trained_pairs == {frozenset((1, 2))}
    assert ("GET", "/api/v1/iterations/11") in sim.api.calls

    sim.progress_path.write_text("not json")
    with pytest.raises(SimulationError, match="not a simulate progress file"):
        sim._started_iterations()
