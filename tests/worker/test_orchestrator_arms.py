"""Baseline arms in the iteration state machine: an iteration with ``train_rm`` false fine-tunes
under its own variant with a named or inherited RM and is done without labels or an RM."""

from __future__ import annotations

from sqlalchemy import select

from server.db.models import Batch, Iteration, Job, Policy, PolicyKind, RewardModel
from tests.worker.fake_worker import CONFIG, Outbox, make_iteration, phase_of, play
from worker.orchestrator import advance_iteration


def _done_parent_with_originals(db, rm_status="ready"):
    parent_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]})
    with db.session() as session:
        parent = session.get(Iteration, parent_id)
        parent.status, parent.phase = "done", "done"
        originals = [Policy(iteration_id=parent_id, task="HandOver", seed=s, config={}) for s in (0, 1)]
        rm = RewardModel(iteration_id=parent_id, status=rm_status, path="reward_models/1")
        session.add_all([*originals, rm])
        session.commit()
        return parent_id, rm.id


def test_a_baseline_arm_fine_tunes_under_its_variant_and_is_done_without_labels_or_an_rm(db):
    send = Outbox()
    parent_id, rm_id = _done_parent_with_originals(db)
    arm = CONFIG | {
        "tasks": ["HandOver"], "train_rm": False, "finetune": {"variant": "task"}, "reward_model_id": rm_id
    }  # fmt: skip
    arm_id = make_iteration(db, arm, parent_id=parent_id, index=2)
    for _ in range(2):  # Alg. 1: one policy after the other
        advance_iteration(db, arm_id, send)
        play(db, send.take())
    assert advance_iteration(db, arm_id, send) == "collecting"
    play(db, send.take())
    assert advance_iteration(db, arm_id, send) == "rendering"
    play(db, send.take())
    assert advance_iteration(db, arm_id, send) == "done"
    assert send == [] and phase_of(db, arm_id) == ("done", "done", None)
    with db.session() as session:
        children = session.scalars(select(Policy).where(Policy.iteration_id == arm_id)).all()
        batches = session.scalars(select(Batch).where(Batch.iteration_id == arm_id)).all()
        models = session.scalars(select(RewardModel).where(RewardModel.iteration_id == arm_id)).all()
        trained = session.scalars(select(Job.kind).where(Job.iteration_id == arm_id)).all()
    assert {c.kind for c in children} == {PolicyKind.task_finetuned}
    assert sorted(c.name for c in children) == ["HandOver-it2-s0-task", "HandOver-it2-s1-task"]
    assert all(c.config["reward_model_id"] == rm_id for c in children)  # the RM that judges them
    assert all(c.config["finetune"] == {"variant": "task"} for c in children)
    assert batches == [] and models == [] and "rm.train" not in trained


def test_an_arm_of_an_arm_fine_tunes_with_the_rm_it_names(db):
    send = Outbox()
    parent_id, rm_id = _done_parent_with_originals(db)
    with db.session() as session:  # the first arm's rows: done, its children, no RM of its own
        first_arm = Iteration(
            index=2, parent_id=parent_id, status="done", phase="done",
            config=CONFIG | {"tasks": ["HandOver"], "train_rm": False},
        )  # fmt: skip
        session.add(first_arm)
        session.flush()
        session.add_all(
            [Policy(iteration_id=first_arm.id, task="HandOver", seed=s, config={}) for s in (0, 1)]
        )
        session.commit()
        first_arm_id = first_arm.id
    ablation = CONFIG | {"tasks": ["HandOver"], "train_rm": False, "finetune": {"variant": "kl_ablation"}}
    unnamed = make_iteration(db, ablation, parent_id=first_arm_id, index=3)
    advance_iteration(db, unnamed, send)
    status, _, error = phase_of(db, unnamed)
    assert status == "failed" and error == (
        f"parent iteration {first_arm_id} has no ready reward model for finetune.variant kl_ablation"
    )
    named = make_iteration(db, ablation | {"reward_model_id": rm_id}, parent_id=first_arm_id, index=3)
    advance_iteration(db, named, send)
    with db.session() as session:
        children = session.scalars(select(Policy).where(Policy.iteration_id == named)).all()
    assert phase_of(db, named)[0] == "running"
    assert {c.kind for c in children} == {PolicyKind.kl_ablation}
    assert {c.config["reward_model_id"] for c in children} == {rm_id}


def test_a_task_only_arm_needs_no_reward_model_at_all(db):
    send = Outbox()
    parent_id, _ = _done_parent_with_originals(db, rm_status="failed")
    arm = CONFIG | {"tasks": ["HandOver"], "train_rm": False, "finetune": {"variant": "task"}}
    arm_id = make_iteration(db, arm, parent_id=parent_id, index=2)
    advance_iteration(db, arm_id, send)
    with db.session() as session:
        children = session.scalars(select(Policy).where(Policy.iteration_id == arm_id)).all()
    assert phase_of(db, arm_id)[0] == "running" and [name for name, _ in send] == ["ppo.train_policy"]
    assert {c.config["reward_model_id"] for c in children} == {None}
