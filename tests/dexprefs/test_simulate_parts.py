"""The measurements of ``dexprefs simulate`` on hand-made rows, and its config errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexprefs.simulate import (
    ExportedBatch,
    SimulationConfig,
    SimulationError,
    binomial_p_at_least,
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
    assert mine == {
        "labels": 4, "policy_rm": 0.5, "original": 0.25, "not_sure": 0.25,
        "decisive": 3, "p_one_sided": 0.5,  # P(X >= 2), X ~ B(3, 1/2) = (3 + 1) / 8
    }  # fmt: skip
    everyone = preference_of(labels, _batch(), None)
    assert everyone["labels"] == 5 and everyone["original"] == pytest.approx(0.4)
    assert preference_of([], _batch(), None) == {
        "labels": 0,
        "policy_rm": None,
        "original": None,
        "not_sure": None,
        "decisive": 0,
        "p_one_sided": None,
    }


def test_the_one_sided_binomial_p_is_exact_and_falls_with_more_decisive_wins() -> None:
    assert binomial_p_at_least(0, 7) == 1.0
    assert binomial_p_at_least(10, 10) == pytest.approx(2.0**-10)
    assert binomial_p_at_least(8, 10) == pytest.approx((45 + 10 + 1) / 1024)
    # 60 of 100 decisive labels for the fine-tuned side: p = 0.028; 55 of 100: p = 0.18.
    assert binomial_p_at_least(60, 100) == pytest.approx(0.02844, abs=1e-4)
    assert binomial_p_at_least(55, 100) > 0.05 > binomial_p_at_least(60, 100)
    with pytest.raises(ValueError, match="need 0 <= k <= n"):
        binomial_p_at_least(4, 3)


def test_criterion_by_set_groups_by_task_kind_and_iteration() -> None:
    rows = criterion_by_set(_batch(), {1: 1.0, 2: 3.0, 3: -1.0, 4: 0.5, 5: 0.25})
    by_key = {(r["task"], r["kind"]): r for r in rows}
    assert by_key[("A", "rm_finetuned")] == {
        "task": "A", "kind": "rm_finetuned", "iteration_id": 2, "mean": 2.0, "std": 1.0, "trajectories": 2,
    }  # fmt: skip
    assert by_key[("A", "original")]["mean"] == -1.0 and by_key[("B", "original")]["trajectories"] == 1


def test_criterion_by_policy_gives_each_policy_with_its_parent() -> None:
    batch = _batch()
    batch.policies[10] |= {"parent_id": 11, "task": "A", "seed": 4}
    batch.policies[11] |= {"parent_id": None, "task": "A", "seed": 4}
    rows = {r["policy_id"]: r for r in criterion_by_policy(batch, {1: 1.0, 2: 3.0, 3: -1.0, 4: 0.5, 5: 0.25})}
    assert set(rows) == {10, 11, 12, 13}
    assert rows[10]["parent_id"] == 11 and rows[10]["kind"] == "rm_finetuned" and rows[10]["task"] == "A"
    assert rows[10]["seed"] == rows[11]["seed"] == 4 and rows[12]["seed"] is None
    assert rows[10]["mean"] == 2.0 and rows[10]["trajectories"] == 2
    assert rows[10]["sem"] == pytest.approx(1.0 / np.sqrt(2))  # std 1 over 2 trajectories
    assert rows[11]["mean"] == -1.0 and rows[11]["sem"] == 0.0 and rows[11]["parent_id"] is None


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
        return {"batch_id": self.batch_id, "train_batch_ids": [self.batch_id]}


def test_a_rerun_waits_on_the_iterations_a_killed_run_started(tmp_path, monkeypatch) -> None:
    from dexprefs.simulate import Simulation, SimulationConfig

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


class _ArmApi:
    """Answers what ``run`` asks of the API besides the iterations themselves: the main iterations'
    details (their RM) and the export of a main iteration finished before the kill."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []
        self.http = type("Http", (), {"headers": {"Authorization": "Bearer t"}})()

    def json(self, method: str, path: str, **_: object) -> dict[str, object]:
        self.calls.append((method, path))
        iteration_id = int(path.rsplit("/", 1)[1])
        return {
            "batch_id": 500 + iteration_id, "train_batch_ids": [500 + iteration_id],
            "reward_model_id": 900 + iteration_id,
        }  # fmt: skip


def test_each_arm_follows_the_main_chain_from_iteration_2_with_its_rm_and_resumes(
    tmp_path, monkeypatch
) -> None:
    from dexprefs.simulate import Simulation
    from dexprefs.simulate.config import Arm

    arms = [Arm("task-only", {"variant": "task"}), Arm("effort", {"variant": "reward_engineering"})]
    config = SimulationConfig(iteration={"tasks": ["HandOver"]}, teachers=[], iterations=3, arms=arms)
    sim = Simulation(_ArmApi(), "http://x", config, [], "pw", tmp_path, say=lambda _: None)
    # Before the kill: main 1 and 2 finished, the task-only arm's iteration 2 (id 21) finished, the
    # effort arm's iteration 2 (id 22) was running.
    for k, iteration_id in ((1, 11), (2, 12)):
        sim._record_started(k, iteration_id)
        (tmp_path / f"iteration-{k}").mkdir()
        (tmp_path / f"iteration-{k}" / "summary.json").write_text(
            json.dumps({"k": k, "iteration_id": iteration_id})
        )
    sim._record_started(2, 21, arms[0])
    sim._record_started(2, 22, arms[1])
    folder = tmp_path / "arms" / "task-only" / "iteration-2"
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"k": 2, "iteration_id": 21}))
    progress = json.loads(sim.progress_path.read_text())
    assert progress == {
        "iterations": {"1": 11, "2": 12},
        "arms": {"effort": {"2": 22}, "task-only": {"2": 21}},
    }

    calls: list[tuple[object, ...]] = []

    def run_iteration(k, parent_id, iteration_id=None, arm=None, reward_model_id=None):
        new_id = iteration_id or 100 * k + (1 + arms.index(arm) if arm else 0)
        calls.append((k, arm.name if arm else None, parent_id, iteration_id, reward_model_id))
        return new_id, {"k": k, "iteration_id": new_id}

    monkeypatch.setattr(sim, "run_iteration", run_iteration)
    monkeypatch.setattr(sim, "_export", lambda batch_id: type("B", (), {"pairs": []})())
    for helper in ("write_plots", "summary_line", "summary_markdown", "arm_comparisons"):
        monkeypatch.setattr(f"dexprefs.simulate.{helper}", lambda *args: "")
    sim.run()
    assert calls == [
        # Iteration 2's effort arm: waited on under its old id, from the originals, with main 1's RM.
        (2, "effort", 11, 22, 911),
        (3, None, 12, None, None),
        # Iteration 3's arms: from each arm's iteration 2, with the RM that fine-tunes main 3.
        (3, "task-only", 21, None, 912),
        (3, "effort", 22, None, 912),
    ]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [r["iteration_id"] for r in summary["arms"]["task-only"]] == [21, 301]
    assert [r["iteration_id"] for r in summary["arms"]["effort"]] == [22, 302]


def _record(k: int, iteration_id: int, kind: str, policy_means: list[float], std: float) -> dict:
    rows = [
        {
            "policy_id": 10 * iteration_id + i,
            "kind": kind,
            "iteration_id": iteration_id,
            "task": "HandOver",
            "seed": i,
            "parent_id": None,
            "mean": m,
            "sem": 0.1,
            "trajectories": 20,
        }
        for i, m in enumerate(policy_means)
    ]
    original = {
        "policy_id": 1, "parent_id": None, "task": "HandOver", "kind": "original", "iteration_id": 1,
        "mean": -9.0, "sem": 0.2, "trajectories": 20,
    }  # fmt: skip
    mean = float(np.mean(policy_means))
    spread = float(np.sqrt(std**2 + np.var(policy_means)))  # the std of the pooled trajectories
    by_set = [
        {
            "task": "HandOver",
            "kind": kind,
            "iteration_id": iteration_id,
            "mean": mean,
            "std": spread,
            "trajectories": 60,
        },
        {
            "task": "HandOver",
            "kind": "original",
            "iteration_id": 1,
            "mean": -9.0,
            "std": 1.0,
            "trajectories": 20,
        },
    ]
    teacher = {"criterion": "jerk", "criterion_by_policy": [*rows, original], "criterion_by_set": by_set}
    return {"k": k, "iteration_id": iteration_id, "teachers": {"t": teacher}}


def test_arm_comparisons_give_the_difference_of_the_fine_tuned_sets_with_its_standard_errors() -> None:
    from dexprefs.simulate import arm_comparisons

    summary = {
        "iterations": [_record(2, 2, "rm_finetuned", [1.0, 2.0, 3.0], 0.5)],
        "arms": {"task-only": [_record(2, 5, "task_finetuned", [0.0, 0.5, 1.0], 0.5)]},
    }
    (c,) = arm_comparisons(summary)
    assert (c["arm"], c["k"], c["teacher"], c["criterion"]) == ("task-only", 2, "t", "jerk")
    assert c["main"]["mean"] == pytest.approx(2.0) and c["arm_set"]["mean"] == pytest.approx(0.5)
    assert c["difference"] == pytest.approx(1.5)
    main_sem = np.sqrt((0.25 + np.var([1.0, 2.0, 3.0])) / 60)
    arm_sem = np.sqrt((0.25 + np.var([0.0, 0.5, 1.0])) / 60)
    assert c["se_trajectories"] == pytest.approx(np.hypot(main_sem, arm_sem))
    seeds = np.hypot(
        np.std([1.0, 2.0, 3.0], ddof=1) / np.sqrt(3), np.std([0.0, 0.5, 1.0], ddof=1) / np.sqrt(3)
    )
    assert c["se_policies"] == pytest.approx(seeds)
    # Paired by original (seed): differences 1, 1.5, 2.
    assert c["paired"]["pairs"] == 3 and c["paired"]["differences"] == pytest.approx([1.0, 1.5, 2.0])
    assert c["paired"]["mean"] == pytest.approx(1.5)
    assert c["paired"]["se"] == pytest.approx(0.5 / np.sqrt(3))
    assert c["paired"]["se"] < c["se_policies"]  # the originals' spread cancels
    assert arm_comparisons({"iterations": [], "arms": summary["arms"]}) == []


def test_paired_difference_pairs_only_lineages_both_chains_fine_tuned() -> None:
    from dexprefs.simulate.report import paired_difference

    main = _record(2, 2, "rm_finetuned", [1.0, 2.0, 3.0], 0.5)
    arm = _record(2, 5, "task_finetuned", [0.0, 4.0], 0.5)  # seeds 0 and 1 only
    paired = paired_difference(main, arm, "t")
    assert paired is not None
    assert paired["lineages"] == [{"task": "HandOver", "seed": 0}, {"task": "HandOver", "seed": 1}]
    assert paired["differences"] == pytest.approx([1.0, -2.0]) and paired["mean"] == pytest.approx(-0.5)
    lone = paired_difference(main, _record(2, 5, "task_finetuned", [0.5], 0.5), "t")
    assert lone is not None and lone["pairs"] == 1 and lone["se"] is None
    for row in arm["teachers"]["t"]["criterion_by_policy"]:
        row.pop("seed", None)  # a summary written before rows carried the seed
    assert paired_difference(main, arm, "t") is None


def _summary_record(k: int) -> dict:
    preference = {"labels": 200, "policy_rm": 0.3, "original": 0.1, "not_sure": 0.6}
    return {
        "k": k,
        "labels": {"train": {"in": 500, "wanted": 500}, "eval": {"in": 200, "wanted": 200} if k > 1 else None},
        "reward_model": {"id": 10 + k, "val_accuracy": 0.9},
        "preference": {
            "tasks": [preference | {"task": "HandOver", "seen": True}],
            "seen": preference, "unseen": {"labels": 0}, "total": preference,
        },
        "success": [{"task": "HandOver", "original": {"mean": 0.7, "std": 0.1, "seeds": 3},
                     "finetuned": {"mean": 0.68, "std": 0.05, "seeds": 3} if k > 1 else None}],
        "consistency_sets": [{"task": "HandOver", "kind": "rm_finetuned", "c_hf": 0.5, "comparisons": 80, "rm_score": 0.0123}],
        "diversity": [{"task": "HandOver", "kind": "original", "mean_pairwise_distance": 1.234, "policies": 3,
                       "trajectories": 60}],
        "teachers": {"t": {"criterion": "jerk", "rm_heldout_accuracy": 0.91, "rm_heldout_pairs": 99,
                           "criterion_by_set": [], "criterion_by_policy": []}},
        "wall_clock": {"to_labeling_s": 1.0, "to_done_s": 2.0, "to_evaluated_s": 3.0},
        "jobs_busy_s": {},
    }  # fmt: skip


def test_summary_markdown_tables_the_binomial_test_c_hf_and_diversity() -> None:
    from dexprefs.simulate import summary_markdown

    text = summary_markdown(
        {"teachers": {"t": {}}, "iterations": [_summary_record(1), _summary_record(2)], "arms": {}}
    )
    # 60 of 80 decisive labels (30 % and 10 % of 200) for the fine-tuned side.
    p = f"{binomial_p_at_least(60, 80):.2g}"
    assert f"| 2 | HandOver | True | - | 30.0 % | 10.0 % | 60.0 % | 200 | 80 | {p} |" in text
    assert f"| 2 | **total** | | | 30.0 % | 10.0 % | 60.0 % | 200 | 80 | {p} |" in text
    assert "| 1 | HandOver | True |" not in text  # iteration 1 has no eval batch
    assert "| 2 | HandOver | rm_finetuned | 0.5 | 80 | 0.0123 |" in text
    assert "| 1 | HandOver | original | 1.23 | 3 | 60 |" in text
    assert "| 2 | HandOver | 0.70 ± 0.10 (3) | 0.68 ± 0.05 (3) |" in text


def test_summary_markdown_gives_each_arm_the_difference_paired_by_original() -> None:
    from dexprefs.simulate import summary_markdown

    def record(iteration_id: int, kind: str, policy_means: list[float]) -> dict:
        out = _summary_record(2) | {"iteration_id": iteration_id}
        teacher = out["teachers"]["t"] | _record(2, iteration_id, kind, policy_means, 0.5)["teachers"]["t"]
        out["teachers"] = {"t": teacher | {"preference": None}}
        return out

    summary = {
        "teachers": {"t": {}},
        "iterations": [_summary_record(1), record(2, "rm_finetuned", [1.0, 2.0, 3.0])],
        "arms": {"task-only": [record(5, "task_finetuned", [0.0, 0.5, 1.0])]},
    }
    text = summary_markdown(summary)
    row = next(line for line in text.splitlines() if line.startswith("| 2 | task-only | t | jerk |"))
    assert row.endswith(f"| +1.5 ({0.5 / np.sqrt(3):.3g}, 3) |"), row
    assert "| +1.5 |" in row  # the unpaired difference of the set means is the same here
