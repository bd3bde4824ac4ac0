"""``dexprefs simulate`` end to end from a fresh database: a server and a worker process, an
oracle teacher labelling through the HTTP API, two iterations with evaluation, a report folder.

Iteration 2 fine-tunes with the RM-only objective of the paper's ablation (eq. rm_obj2, `r_HF -
beta * log(pi / pi_original)`, beta 1), not the paper's `r_task + 0.2 c r_HF`: with originals this
far from converged, the task term moves the policies further than the RM does, and under it the
fine-tuned set comes out worse on every criterion tried
(docs/experiments/2026-12-14-loop-before-competent-originals/README.md).
Without it, the RM's pull is what the criterion measures.

The teacher's criterion is finger spread (neighbouring fingers' flexion apart, less is better), a
property of posture: the mean actions set it (they are position targets), so a policy can change
it within 100 iterations, and the RM learns it from sampled rollouts. Joint-limit margin moves as
reliably, but at this budget its first RM's held-out accuracy (78.7-79.4 %) stays under the 80 %
asserted below; action magnitude and jerk are mostly the exploration noise, which PPO moves
slowly.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from tests.conftest import ROOT

SMOKE = json.loads((ROOT / "docs" / "results" / "smoke.json").read_text())
"""The smallest loop (`dexprefs simulate --config docs/results/smoke.json`): 3 tiny originals
(10 PPO iterations, so they fail the task but differ), 10 sampled rollouts each, 240 pairs a
batch, an RM of 1000 steps at batch 512, and a fine-tune of 100 iterations with eq. rm_obj2 at
beta 1 (at beta 20 nothing moves)."""
TINY = SMOKE["iteration"]
CRITERION = SMOKE["teachers"][0].split("criterion=")[1]


def _report(out, k):
    return json.loads((out / f"iteration-{k}" / "report.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(780)
def test_simulate_two_iterations_from_a_fresh_database(tmp_path):
    config = ROOT / "docs" / "results" / "smoke.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEXPREFS_")} | {
        "DEXPREFS_DATA_DIR": str(tmp_path / "data"),  # the simulation's accounts file
        "DEXPREFS_DATABASE_URL": f"sqlite:///{tmp_path / 'dexprefs.sqlite'}",
        "DEXPREFS_BROKER_URL": f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}",
        "DEXPREFS_RESULT_BACKEND": f"db+sqlite:///{tmp_path / 'results.sqlite'}",
        "DEXPREFS_ARTIFACTS_DIR": str(tmp_path / "artifacts"),
        # Two threads: the RM's 512-wide layers train about 1.5 times as fast as on one (2 cores).
        "DEXPREFS_TORCH_THREADS": "2",
    }
    out = tmp_path / "report"
    command = [sys.executable, "-m", "dexprefs.cli", "simulate", "--config", str(config), "--out", str(out)]
    # The 720 s limit leaves room over the ~405 s the smoke loop takes alone on 2 cores.
    # Its own session, so that a timeout also stops the server and the workers it started.
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        _, stderr = process.communicate(timeout=720)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        _, stderr = process.communicate(timeout=60)
        pytest.fail("dexprefs simulate took over 720 s:\n" + stderr[-3000:])
    run = subprocess.CompletedProcess(command, process.returncode, "", stderr)
    logs = "".join(p.read_text()[-3000:] for p in (out / "logs").glob("*.log")) if out.exists() else ""
    assert run.returncode == 0, run.stderr[-4000:] + logs

    summary = json.loads((out / "summary.json").read_text())
    first, second = summary["iterations"]
    assert second["parent_id"] == first["iteration_id"]
    for record in (first, second):
        # Every pair that was served got its label, through the API, from the teacher.
        assert record["unlabelled_pairs"] == []
        assert (
            record["labels"]["train"]["in"] == record["labels"]["train"]["wanted"] == TINY["pairs_per_batch"]
        )
        assert record["reward_model"]["status"] == "ready"
        assert record["teachers"]["oracle"]["rm_heldout_pairs"] >= 20
    assert first["reward_model"]["id"] != second["reward_model"]["id"]
    # Each RM learned the teacher's criterion on pairs it never saw labelled, within-policy pairs
    # included; the second is also judged on the fine-tuned trajectories and their pairs with the
    # originals. 0.8 sits under the smoke config's 85-91 % (RM 1, 195 held-out pairs) and 84-88 %
    # (RM 2, 1290) at its 240 pairs a batch; with 120 pairs RM 2 gives 78-82 %.
    for record in (first, second):
        assert record["teachers"]["oracle"]["rm_heldout_accuracy"] > 0.8, record["teachers"]["oracle"]
    assert first["labels"]["eval"] is None  # iteration 1 trained originals only
    evaluated = second["labels"]["eval"]
    assert evaluated["in"] == evaluated["wanted"] > 0
    assert second["preference"]["total"]["labels"] == evaluated["in"]

    # The criterion is measured for both policy sets of every task, from the exported arrays.
    by_set = {(r["task"], r["kind"]): r for r in second["teachers"]["oracle"]["criterion_by_set"]}
    for task in TINY["tasks"]:
        assert (
            by_set[(task, "rm_finetuned")]["trajectories"]
            == by_set[(task, "original")]["trajectories"]
            == 3 * TINY["rollouts_per_checkpoint"]
        )
    # The RM moved the policies toward what the teacher prefers, measured by the hidden criterion
    # on the exported arrays. The set means are compared, not single policies: a set's mean rises
    # by 0.0005-0.0008 (from -0.0055 to -0.0060), while a single policy can fall by up to 0.0001.
    for task in TINY["tasks"]:
        assert by_set[(task, "rm_finetuned")]["mean"] > by_set[(task, "original")]["mean"], by_set
    # Each fine-tuned policy is reported against the original it started from.
    per_policy = {r["policy_id"]: r for r in second["teachers"]["oracle"]["criterion_by_policy"]}
    children = [r for r in per_policy.values() if r["kind"] == "rm_finetuned"]
    assert len(children) == TINY["seeds_per_task"] * len(TINY["tasks"])
    assert all(per_policy[c["parent_id"]]["kind"] == "original" for c in children)
    # The compare-with-parent pairs gave the originals comparisons against the fine-tuned set.
    assert any(r["kind"] == "original" and r["comparisons"] > 0 for r in _report(out, 2)["consistency_sets"])

    for name in ("summary.md", "rm_accuracy.png", "preference.png", "criteria.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "iteration-2" / "report.json").exists()
    assert "Policy+RM" in (out / "summary.md").read_text()
    # ... and summary.md lists each of them beside its parent.
    table = (out / "summary.md").read_text().split("against the policy each started from")[1]
    for child in children:
        assert f"| {child['policy_id']} (rm_finetuned) | {child['parent_id']} |" in table, table
