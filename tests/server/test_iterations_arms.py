"""Baseline arms over REST: an iteration that fine-tunes with a named ready RM and trains none of
its own (``reward_model_id``, ``train_rm``), and the policy kind each fine-tuning variant makes."""

from __future__ import annotations

from server.db.models import Iteration

BODY = {"tasks": ["HandOver"], "seeds_per_task": 2, "ppo": {"total_iterations": 4}, "pairs_per_batch": 3}


def test_a_baseline_arm_names_its_rm_and_is_refused_without_a_parent_or_a_ready_rm(client, admin, db):
    from server.db.models import RewardModel

    post = lambda body: client.post("/api/v1/iterations", headers=admin.headers, json=body)  # noqa: E731
    orphan = post(BODY | {"train_rm": False})
    assert orphan.status_code == 422 and orphan.json()["detail"].startswith("train_rm: false needs a parent")
    first = post(BODY).json()["id"]
    with db.session() as session:
        session.get(Iteration, first).status = "done"
        training = RewardModel(iteration_id=first, status="training")
        ready = RewardModel(iteration_id=first, status="ready", path="reward_models/x")
        session.add_all([training, ready])
        session.commit()
        training_id, ready_id = training.id, ready.id
    missing = post(BODY | {"train_rm": False, "reward_model_id": 9999, "parent_id": first})
    assert missing.status_code == 422
    assert missing.json()["detail"] == "reward_model_id: reward model 9999 does not exist"
    busy = post(BODY | {"train_rm": False, "reward_model_id": training_id, "parent_id": first})
    assert busy.json()["detail"] == f"reward_model_id: reward model {training_id} is training, not ready"
    scratch = post(BODY | {"reward_model_id": ready_id, "from_scratch": True})
    assert scratch.status_code == 422 and scratch.json()["detail"].startswith("reward_model_id: an iteration")

    arm = post(BODY | {"train_rm": False, "finetune": {"variant": "task"}, "reward_model_id": ready_id})
    assert arm.status_code == 202, arm.text
    arm_id = arm.json()["id"]
    detail = client.get(f"/api/v1/iterations/{arm_id}", headers=admin.headers).json()
    assert detail["parent_id"] == first and detail["config"]["train_rm"] is False
    assert detail["config"]["reward_model_id"] == ready_id
    totals = {p["phase"]: p["total"] for p in detail["progress"]}
    assert totals["labeling"] == 0 and totals["training_rm"] == 0

    with db.session() as session:
        session.get(Iteration, arm_id).status = "done"
        session.commit()
    # A done arm is continued only when named: the default parent is still the main chain's.
    follow = post(BODY).json()["id"]
    assert client.get(f"/api/v1/iterations/{follow}", headers=admin.headers).json()["parent_id"] == first
    rm_of_arm = post(BODY | {"train_rm": False, "parent_id": arm_id})
    assert rm_of_arm.status_code == 422
    assert rm_of_arm.json()["detail"].startswith(
        f"reward_model_id: iteration {arm_id} trained no reward model (train_rm false), and finetune.variant rm"
    )
    task_of_arm = post(BODY | {"train_rm": False, "parent_id": arm_id, "finetune": {"variant": "task"}})
    assert task_of_arm.status_code == 202
    assert post(BODY | {"train_rm": "no"}).status_code == 422


def test_every_fine_tuning_variant_makes_its_own_policy_kind():
    from typing import get_args

    from server.db.models import FINETUNE_VARIANT_KIND, FINETUNED_KINDS, RM_VARIANTS
    from worker.training.finetune import RewardVariant

    assert set(FINETUNE_VARIANT_KIND) == set(get_args(RewardVariant))
    assert set(FINETUNE_VARIANT_KIND.values()) == FINETUNED_KINDS and len(FINETUNED_KINDS) == 4
    assert set(FINETUNE_VARIANT_KIND) > RM_VARIANTS
