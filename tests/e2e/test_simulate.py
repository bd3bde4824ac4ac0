"""``dexprefs simulate`` end to end from a fresh database, from originals that solve HandOver: a
server and a worker process, an oracle teacher labelling through the HTTP API, two iterations with
evaluation, a report folder.

The originals start from a competent HandOver policy (``competent_handover``: ``dexprefs train``
with the ``cpu`` preset and the success bonus, cached under ``tests/artifacts/``), and iteration 2
fine-tunes them with the paper's objective, ``r_task + 0.2 c r_HF`` (eq. rm_obj1). The config is
``docs/results/acceptance.json``; the test names the cached run as its ``pretrained`` originals.

The teacher's criterion is finger spread (neighbouring fingers' flexion apart, less is better), a
property of posture: the mean actions set it (they are position targets), so a fine-tune of 100
PPO iterations can change it, and the RM learns it from deterministic rollouts of four policies.

The originals train 10 iterations at lr 1e-5 from the pretrained checkpoint, so that they stay the
policy that succeeds; the fine-tune runs 100 iterations at lr 3e-5. Each policy's success is its
last checkpoint's deterministic evaluation on 128 episodes, and a fine-tune is evaluated on the
same episode seed as its original.

Four seeds of 16 rollouts each, because both assertions sit a few standard deviations from their
bounds. Measured from one fixture (originals 0.77-0.81), each fine-tune set of 3 seeds with 8
rollouts per policy: the set's criterion changed by +0.0050, +0.0086 and -0.0009 (one fresh-clone
run of this test, which failed), its success by -0.03, -0.06 and -0.05; per seed the criterion
change ranged -0.005 to +0.017 and the success change -0.12 to +0.08; the criterion's standard
error per policy is 0.002-0.004 on 8 rollouts. With those spreads, 4 seeds and twice the
rollouts cut the standard error of the set's criterion change from about 0.0033 to 0.0024 against
a mean change near +0.005, and of its success change from about 0.04 to 0.035. The first run at
4 x 16 (same fixture): criterion -0.0802 -> -0.0745 (every seed up, +0.004 to +0.010), success
0.76 -> 0.74, in 12.4 minutes beside a training run on the 2 cores. The criterion's rise is the fine-tune's, not yet the RM's: the same fine-tunes with the
task reward alone (alpha 0) changed it by +0.009, and 300 iterations instead of 100 by +0.011 at a
success loss of 0.14. An earlier fixture (originals 0.375-0.45) changed by +0.09, +0.09, +0.07,
+0.07, +0.04 and -0.07 in success over six runs. Each train batch holds 192 of the cross-policy
pairs of the 64 originals' rollouts."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

ACCEPTANCE = json.loads((ROOT / "docs" / "results" / "acceptance.json").read_text())
LOOP = ACCEPTANCE["iteration"]
CRITERION = ACCEPTANCE["teachers"][0].split("criterion=")[1]

COMPETENT_RUN = [
    "--task", "HandOver", "--env-steps", "500000", "--preset", "cpu", "--seed", "2",
    "--set", "success_bonus=1.0", "--eval-every", "50000", "--eval-episodes", "32",
]  # fmt: skip
"""The fixture's policy: seed 2 of the `cpu` preset with the success bonus takes off near 0.25M
env steps on HandOver (docs/ppo.md); 0.5M take about 5 minutes on 2 cores."""
COMPETENT_SUCCESS = 0.4
"""The fixture's last recorded evaluation (32 deterministic episodes) must reach this, or the test
would not start from originals that succeed."""

RM_ACCURACY = 0.6
"""Each RM's held-out accuracy against the teacher's noiseless criterion must beat this. The
deterministic rollouts of three nearly equal policies differ less than the smoke loop's: with 10
rollouts, 240 pairs and 1000 RM steps the first RM scored 70.8 % and 78.5 % in two runs (195
held-out pairs), the second 80.9 % (1290); with 8 rollouts and 500 steps, 85.7 % (192 pairs, 84
held-out pairs, all within one policy) and 83.0 % (240 pairs, 696 held out)."""


def _child_env(tmp_path: Path) -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("DEXPREFS_")} | {
        "DEXPREFS_DATA_DIR": str(tmp_path / "data"),  # the simulation's accounts file
        "DEXPREFS_DATABASE_URL": f"sqlite:///{tmp_path / 'dexprefs.sqlite'}",
        "DEXPREFS_BROKER_URL": f"sqla+sqlite:///{tmp_path / 'broker.sqlite'}",
        "DEXPREFS_RESULT_BACKEND": f"db+sqlite:///{tmp_path / 'results.sqlite'}",
        "DEXPREFS_ARTIFACTS_DIR": str(tmp_path / "artifacts"),
        # Two threads: the RM's 512-wide layers train about 1.5 times as fast as on one (2 cores).
        "DEXPREFS_TORCH_THREADS": "2",
    }


def _run(
    command: list[str], env: dict[str, str], timeout: float, what: str
) -> subprocess.CompletedProcess[str]:
    # Its own session, so that a timeout also stops the server and the workers it started.
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        _, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        _, stderr = process.communicate(timeout=60)
        pytest.fail(f"{what} took over {timeout:g} s:\n" + stderr[-3000:])
    return subprocess.CompletedProcess(command, process.returncode, "", stderr)


def _evaluations(run_dir: Path) -> list[dict[str, str]]:
    if not (run_dir / "curve.csv").exists():
        return []
    with open(run_dir / "curve.csv") as fh:
        return [row for row in csv.DictReader(fh) if row["eval_success_rate"]]


@pytest.fixture(scope="session")
def competent_handover(tmp_path_factory) -> Path:
    """The best recorded checkpoint of a HandOver run, trained by ``dexprefs train`` once and kept
    under ``tests/artifacts/`` (named by its command, so another recipe trains anew). The best, not
    the last: just after take-off the recorded evaluations of one run swing (0.16-0.75 over its last
    0.2M env steps here)."""
    key = hashlib.sha256(json.dumps(COMPETENT_RUN).encode()).hexdigest()[:12]
    run_dir = ROOT / "tests" / "artifacts" / f"competent-handover-{key}"
    evaluations = _evaluations(run_dir)
    if not evaluations or int(evaluations[-1]["global_step"]) < 500_000:  # a run cut short resumes
        env = _child_env(tmp_path_factory.mktemp("competent")) | {"DEXPREFS_TORCH_THREADS": "1"}
        command = [sys.executable, "-m", "dexprefs.cli", "train", *COMPETENT_RUN, "--out", str(run_dir)]
        run = _run(command, env, 900, "training the competent HandOver policy")
        assert run.returncode == 0, run.stderr[-4000:]
        evaluations = _evaluations(run_dir)
    best = max(reversed(evaluations), key=lambda row: float(row["eval_success_rate"]))
    assert float(best["eval_success_rate"]) >= COMPETENT_SUCCESS, evaluations
    return run_dir / "checkpoints" / f"iter_{int(best['iteration']):06d}"


def _report(out, k):
    return json.loads((out / f"iteration-{k}" / "report.json").read_text())


@pytest.mark.slow
@pytest.mark.timeout(2700)  # the fixture's training (at most 900 s) and the loop (1500 s)
def test_simulate_fine_tunes_competent_originals_with_the_papers_objective(tmp_path, competent_handover):
    config = tmp_path / "acceptance.json"
    config.write_text(json.dumps(ACCEPTANCE | {"pretrained": {"HandOver": str(competent_handover)}}))
    out = tmp_path / "report"
    command = [sys.executable, "-m", "dexprefs.cli", "simulate", "--config", str(config), "--out", str(out)]
    # At 4 seeds x 16 rollouts the loop took 12.4 minutes beside one niced training run on the 2
    # cores and over 17 beside two; the last CI run took 3.3 minutes at 3 x 8.
    run = _run(command, _child_env(tmp_path), 1500, "dexprefs simulate")
    logs = "".join(p.read_text()[-3000:] for p in (out / "logs").glob("*.log")) if out.exists() else ""
    assert run.returncode == 0, run.stderr[-4000:] + logs

    summary = json.loads((out / "summary.json").read_text())
    first, second = summary["iterations"]
    assert second["parent_id"] == first["iteration_id"]
    for record in (first, second):
        # Every pair that was served got its label, through the API, from the teacher.
        assert record["unlabelled_pairs"] == []
        assert (
            record["labels"]["train"]["in"] == record["labels"]["train"]["wanted"] == LOOP["pairs_per_batch"]
        )
        assert record["reward_model"]["status"] == "ready"
        assert record["teachers"]["oracle"]["rm_heldout_pairs"] >= 20
        assert record["teachers"]["oracle"]["rm_heldout_accuracy"] > RM_ACCURACY, record["teachers"]["oracle"]
    assert first["reward_model"]["id"] != second["reward_model"]["id"]
    assert first["labels"]["eval"] is None  # iteration 1 trained originals only
    evaluated = second["labels"]["eval"]
    assert evaluated["in"] == evaluated["wanted"] > 0
    assert second["preference"]["total"]["labels"] == evaluated["in"]

    # The originals started from the competent policy and still succeed; the paper's objective
    # keeps that success (a fall of at most 0.1) ...
    (success,) = second["success"]
    assert success["original"]["mean"] >= COMPETENT_SUCCESS - 0.15, success
    assert success["finetuned"]["mean"] >= success["original"]["mean"] - 0.1, success
    # ... while moving the policies toward what the teacher prefers, by the hidden criterion on the
    # exported arrays: the fine-tuned set's mean against the originals'.
    by_set = {(r["task"], r["kind"]): r for r in second["teachers"]["oracle"]["criterion_by_set"]}
    finetuned, original = by_set[("HandOver", "rm_finetuned")], by_set[("HandOver", "original")]
    assert (
        finetuned["trajectories"]
        == original["trajectories"]
        == LOOP["seeds_per_task"] * LOOP["rollouts_per_checkpoint"]
    )
    assert finetuned["mean"] > original["mean"], by_set
    # Each fine-tuned policy is reported against the original it started from.
    per_policy = {r["policy_id"]: r for r in second["teachers"]["oracle"]["criterion_by_policy"]}
    children = [r for r in per_policy.values() if r["kind"] == "rm_finetuned"]
    assert len(children) == LOOP["seeds_per_task"]
    assert all(per_policy[c["parent_id"]]["kind"] == "original" for c in children)
    # The compare-with-parent pairs gave the originals comparisons against the fine-tuned set.
    assert any(r["kind"] == "original" and r["comparisons"] > 0 for r in _report(out, 2)["consistency_sets"])

    for name in ("summary.md", "rm_accuracy.png", "preference.png", "criteria.png"):
        assert (out / name).stat().st_size > 0, name
    assert "Policy+RM" in (out / "summary.md").read_text()
    table = (out / "summary.md").read_text().split("against the policy each started from")[1]
    for child in children:
        assert f"| {child['policy_id']} (rm_finetuned) | {child['parent_id']} |" in table, table
