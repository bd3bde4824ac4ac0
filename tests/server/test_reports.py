"""The iteration report, GET /api/v1/reports/{iteration_id} and ``dexprefs report ID``, over the
rows of tests/server/loop_rows.py with hand-counted labels (no worker)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from server.db.models import Iteration, Job, JobStatus
from tests.server.loop_rows import TASKS, build_loop, label_the_loop, post_evaluate

# --- GET /api/v1/reports/{iteration_id} -----------------------------------------------------------


def _report(client, admin, iteration_id):
    response = client.get(f"/api/v1/reports/{iteration_id}", headers=admin.headers)
    assert response.status_code == 200, response.text
    return response.json()


def test_report_preference_success_and_consistency_against_hand_counts(
    client, admin, db, settings, make_user, sent
):
    loop = build_loop(db, settings)
    evaluated = post_evaluate(client, admin, loop.it2).json()
    label_the_loop(db, loop, evaluated["batch_id"], make_user("labeler").id)
    report = _report(client, admin, loop.it2)
    assert set(report) == {
        "iteration", "reward_model", "labels", "evaluation", "preference", "success", "consistency",
        "consistency_sets", "diversity", "labelers",
    }  # fmt: skip
    assert report["iteration"] == {
        "id": loop.it2, "index": 2, "status": "done", "phase": "done", "parent_id": loop.it1, "tasks": TASKS
    }  # fmt: skip
    assert report["reward_model"] == {
        "id": loop.rm2, "status": "ready", "val_accuracy": 0.75, "val_loss": 0.61, "labels": 12, "pairs": 10,
        "windows": 480,
    }  # fmt: skip
    # eval: 11 pairs x 2 wanted + the gold pair's 1; 6 labels + the gold one (the repeat is not counted)
    assert report["labels"] == {"train": {"in": 1, "wanted": 1}, "eval": {"in": 7, "wanted": 23}}
    assert report["evaluation"] == {
        "batch_id": evaluated["batch_id"], "size": 11, "job_id": evaluated["job_id"], "job_status": "queued",
        "reward_model_id": None, "analysed": False,
    }  # fmt: skip

    preference = report["preference"]
    assert preference["reward_model_id"] == loop.rm1
    hand = {t["task"]: t for t in preference["tasks"]}
    assert hand["HandOver"] == {
        "task": "HandOver", "seen": True, "paper": "seen", "policy_rm": 0.5, "original": 0.25,
        "not_sure": 0.25, "labels": 4,
    }  # fmt: skip
    # Unseen by this RM, but one of the paper's seen tasks: both are reported.
    assert hand["CatchUnderarm"] == {
        "task": "CatchUnderarm", "seen": False, "paper": "seen", "policy_rm": 0.0, "original": 0.5,
        "not_sure": 0.5, "labels": 2,
    }  # fmt: skip
    assert preference["seen"] == {"policy_rm": 0.5, "original": 0.25, "not_sure": 0.25, "labels": 4}
    assert preference["unseen"] == {"policy_rm": 0.0, "original": 0.5, "not_sure": 0.5, "labels": 2}
    assert preference["total"] == pytest.approx(
        {"policy_rm": 2 / 6, "original": 2 / 6, "not_sure": 2 / 6, "labels": 6}
    )
    assert preference["paper_seen"] == preference["total"] and preference["paper_unseen"] is None

    success = {row["task"]: row for row in report["success"]}
    assert success["HandOver"]["original"] == pytest.approx({"mean": 0.7, "std": 0.1, "seeds": 2})
    assert success["HandOver"]["finetuned"] == pytest.approx({"mean": 0.7, "std": 0.2, "seeds": 2})
    assert success["CatchUnderarm"]["original"] == pytest.approx({"mean": 0.3, "std": 0.1, "seeds": 2})
    assert success["CatchUnderarm"]["finetuned"] == {"mean": 0.1, "std": 0.0, "seeds": 1}  # one unmeasured

    c = {(row["task"], row["kind"], row["policy_id"]): row for row in report["consistency"]}
    assert len(c) == 8 and all(row["rm_score"] is None for row in report["consistency"])

    def policy(kind, task, seed):
        pid = (loop.originals if kind == "original" else loop.finetuned)[(task, seed)]
        row = c[(task, kind, pid)]
        assert row["iteration_id"] == (loop.it1 if kind == "original" else loop.it2)
        return row["c_hf"], row["comparisons"]

    # train +1 -1 +1 (Not Sure), eval -1 +1 (Not Sure)
    assert policy("original", "HandOver", 0) == pytest.approx((1 / 5, 5))
    assert policy("original", "HandOver", 1) == pytest.approx((-0.5, 4))  # train -1 +1 -1, eval -1
    assert policy("rm_finetuned", "HandOver", 0) == pytest.approx((-1 / 3, 3))  # eval +1 -1 (NS), train -1
    assert policy("rm_finetuned", "HandOver", 1) == (1.0, 2)  # eval +1, train +1
    assert policy("original", "CatchUnderarm", 0) == (1.0, 1)
    assert policy("rm_finetuned", "CatchUnderarm", 0) == (-1.0, 1)
    assert policy("original", "CatchUnderarm", 1) == (None, 0)  # only a Not Sure
    sets = {
        (row["task"], row["kind"]): (row["c_hf"], row["comparisons"]) for row in report["consistency_sets"]
    }
    assert sets[("HandOver", "original")] == pytest.approx((-1 / 3, 3))  # pairs inside the set do not count
    assert sets[("HandOver", "rm_finetuned")] == pytest.approx((1 / 3, 3))
    assert sets[("CatchUnderarm", "original")] == (1.0, 1)
    assert sets[("CatchUnderarm", "rm_finetuned")] == (-1.0, 1)
    assert report["diversity"] == []
    # Labeler quality over this iteration's batches: its train label and the eight eval-batch labels
    # (repeat and gold included), not iteration 1's four; the global report has all thirteen.
    (mine,) = report["labelers"]["labelers"]
    assert mine["labels"] == 9 and mine["repeats"] == 1 and mine["self_consistency"] == 0.0
    assert mine["gold_labels"] == 1 and mine["gold_accuracy"] == 1.0
    (everything,) = client.get("/api/v1/reports/labelers", headers=admin.headers).json()["labelers"]
    assert everything["labels"] == 13 and everything["username"] == mine["username"]


def test_report_after_the_analysis_has_rm_scores_and_diversity(client, admin, db, settings, sent):
    loop = build_loop(db, settings)
    evaluated = post_evaluate(client, admin, loop.it2).json()
    scores = {str(pid): 0.1 * i for i, pid in enumerate([*loop.originals.values(), *loop.finetuned.values()])}
    diversity = [
        {"task": "HandOver", "kind": "original", "mean_pairwise_distance": 3.5, "rms_step_distance": 0.35,
         "pairs": 9, "align_length": 100, "policies": 2, "trajectories": 3,
         "tsne_path": f"reports/iteration-{loop.it2}/tsne-HandOver.png"},
    ]  # fmt: skip
    with db.session() as session:
        iteration = session.get(Iteration, loop.it2)
        iteration.results = {
            "evaluation": {
                "reward_model_id": loop.rm2, "trajectory_scores": {}, "policy_scores": scores,
                "diversity": diversity, "finished_at": "2026-01-01T00:00:00+00:00",
            }
        }  # fmt: skip
        session.get(Job, evaluated["job_id"]).status = JobStatus.succeeded
        session.commit()
    report = _report(client, admin, loop.it2)
    assert report["evaluation"]["analysed"] and report["evaluation"]["reward_model_id"] == loop.rm2
    assert report["evaluation"]["job_status"] == "succeeded"
    assert {str(row["policy_id"]): row["rm_score"] for row in report["consistency"]} == pytest.approx(scores)
    sets = {(row["task"], row["kind"]): row["rm_score"] for row in report["consistency_sets"]}
    hand = [scores[str(loop.originals[("HandOver", s)])] for s in (0, 1)]
    assert sets[("HandOver", "original")] == pytest.approx(sum(hand) / 2)
    keys = ("task", "kind", "mean_pairwise_distance", "policies", "trajectories", "tsne_path")
    assert report["diversity"] == [{key: diversity[0][key] for key in keys}]


def test_report_of_a_first_iteration_and_errors(client, admin, db, settings, make_user):
    loop = build_loop(db, settings)
    report = _report(client, admin, loop.it1)
    assert report["evaluation"] is None and report["labels"]["eval"] is None
    assert report["labels"]["train"] == {"in": 0, "wanted": 4}
    assert [row["finetuned"] for row in report["success"]] == [None, None]
    assert report["success"][0]["original"] == pytest.approx({"mean": 0.7, "std": 0.1, "seeds": 2})
    assert {row["kind"] for row in report["consistency"]} == {"original"} and len(report["consistency"]) == 4
    empty = {"policy_rm": None, "original": None, "not_sure": None, "labels": 0}
    assert report["preference"]["total"] == empty
    assert report["preference"]["seen"]["labels"] == 0 and report["preference"]["unseen"]["policy_rm"] is None
    assert client.get("/api/v1/reports/999", headers=admin.headers).status_code == 404
    assert client.get(f"/api/v1/reports/{loop.it1}", headers=make_user("labeler").headers).status_code == 403
    with db.session() as session:  # an arm (train_rm false) makes no train batch and wants no labels
        arm = Iteration(
            index=9, parent_id=loop.it1, status="done", phase="done",
            config={"tasks": ["HandOver"], "pairs_per_batch": 5, "train_rm": False},
        )  # fmt: skip
        session.add(arm)
        session.commit()
        arm_id = arm.id
    assert _report(client, admin, arm_id)["labels"]["train"] == {"in": 0, "wanted": 0}


# --- dexprefs report ID -----------------------------------------------------------------------------


def test_cli_report(db, settings, make_user, settings_env, sent):
    from dexprefs.cli import app
    from server.services.evaluation import evaluate

    loop = build_loop(db, settings)
    with db.session() as session:
        batch_id = evaluate(session, settings, loop.it2).batch_id
    label_the_loop(db, loop, batch_id, make_user("labeler").id)
    runner = CliRunner()
    shown = runner.invoke(app, ["report", str(loop.it2)], terminal_width=200)
    assert shown.exit_code == 0, shown.output
    needles = ("Preference", "HandOver", "50.0%", "unseen", "0.700 ± 0.100 (2 seeds)", "c_HF", "-0.500")
    for needle in needles:
        assert needle in shown.stdout, shown.stdout
    raw = runner.invoke(app, ["report", str(loop.it2), "--json"])
    assert raw.exit_code == 0, raw.output
    parsed = json.loads(raw.stdout)
    assert parsed["preference"]["seen"]["labels"] == 4 and parsed["labels"]["eval"]["in"] == 7
    missing = runner.invoke(app, ["report", "999"])
    assert missing.exit_code == 1 and "iteration 999 does not exist" in missing.output
    assert len(missing.output.strip().splitlines()) == 1


def test_the_papers_split_is_the_registry_s_and_names_every_task():
    import sim
    from server.schemas.reports import PAPER_SEEN_TASKS, PAPER_UNSEEN_TASKS, paper_split

    assert (list(PAPER_SEEN_TASKS), list(PAPER_UNSEEN_TASKS)) == (
        list(sim.SEEN_TASKS),
        list(sim.UNSEEN_TASKS),
    )
    assert {task: paper_split(task) for task in ("HandOver", "GraspAndPlaceEgg", "NoSuchTask")} == {
        "HandOver": "seen", "GraspAndPlaceEgg": "unseen", "NoSuchTask": None
    }  # fmt: skip
    # the optional tasks (in neither of the paper's lists) have no split; every other task has one
    assert [task for task in sim.list_tasks() if paper_split(task) is None] == list(sim.OPTIONAL_TASKS)
