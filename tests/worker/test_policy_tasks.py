"""Policy rows through the PPO trainer and trajectory collection, on a real task at tiny budgets."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from server.artifacts import ArtifactStore
from server.db.models import Checkpoint, Policy, TrainingMetric, Trajectory, VideoStatus
from worker.policies import collect_checkpoint, train_policy_row

TINY = {
    "num_envs": 8,
    "total_iterations": 4,
    "checkpoint_every": 2,
    "eval_episodes": 2,
    "keep_success_threshold": 0.0,
    "actor_hidden": [32, 32],
    "critic_hidden": [32, 32],
}


@pytest.mark.slow
def test_train_two_policies_in_order_then_collect(db, settings):
    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        first = Policy(task="HandOver", seed=1, config=TINY | {"variant": "diversity"})
        second = Policy(task="HandOver", seed=2, config=TINY | {"variant": "diversity"})
        session.add_all([first, second])
        session.commit()
        first_id, second_id = first.id, second.id

    with pytest.raises(RuntimeError, match="no checkpoint yet"):
        train_policy_row(db, store, second_id)
    steps: list[tuple[int, int]] = []
    assert train_policy_row(db, store, first_id, progress=lambda i, n: steps.append((i, n))) == 4
    assert steps[-1] == (4, 4)
    assert train_policy_row(db, store, second_id) == 4  # trained against the first
    assert train_policy_row(db, store, first_id) == 4  # run again: resumes at the end, no new rows

    with db.session() as session:
        metrics = session.scalars(select(TrainingMetric).where(TrainingMetric.policy_id == first_id)).all()
        assert sorted(m.step for m in metrics) == [1, 2, 3, 4]
        assert all(np.isfinite(m.values["task_reward"]) for m in metrics)
        assert metrics[0].values["n_finished"] == 0
        second_metrics = session.scalars(
            select(TrainingMetric).where(TrainingMetric.policy_id == second_id)
        ).all()
        assert second_metrics[0].values["n_finished"] == 1
        checkpoints = session.scalars(
            select(Checkpoint).where(Checkpoint.policy_id == first_id).order_by(Checkpoint.step)
        ).all()
        assert [c.step for c in checkpoints] == [2, 4]
        assert all(c.kept and c.success_rate is not None for c in checkpoints)
        checkpoint_id = checkpoints[-1].id

    ids = collect_checkpoint(db, store, checkpoint_id, num_rollouts=2)
    assert len(ids) == 2 and collect_checkpoint(db, store, checkpoint_id, num_rollouts=2) == ids
    with db.session() as session:
        rows = session.scalars(select(Trajectory).where(Trajectory.id.in_(ids))).all()
    for row in rows:
        assert row.policy_id == first_id and row.video_status == VideoStatus.pending
        with np.load(store.path(row.npz_path)) as arrays:
            assert arrays["joint_pos"].shape == (row.length, 2, 24)
            assert arrays["actions"].shape == (row.length, 2, 20)
            assert arrays["qpos"].shape[0] == row.length


@pytest.mark.slow
def test_a_policy_row_takes_a_preset_and_a_budget_in_env_steps(db, settings):
    import json

    from worker.training.ppo.checkpoints import latest_checkpoint
    from worker.training.ppo.config import PRESETS

    store = ArtifactStore(settings.artifacts_dir)
    config = {"preset": "cpu", "env_steps": 200, "num_envs": 8, "checkpoint_every": 2, "eval_episodes": 0}
    with db.session() as session:
        policy = Policy(task="HandOver", seed=0, config=config)
        session.add(policy)
        session.commit()
        policy_id = policy.id
    # 8 envs x 8 steps = 64 per iteration: 4 iterations are the fewest that cover 200 env steps.
    assert train_policy_row(db, store, policy_id) == 4
    saved = json.loads((latest_checkpoint(store.path(f"policies/{policy_id}")) / "config.json").read_text())
    assert saved["total_iterations"] == 4 and saved["num_envs"] == 8
    assert saved["adaptive_lr"] is PRESETS["cpu"]["adaptive_lr"]
    assert saved["actor_hidden"] == list(PRESETS["cpu"]["actor_hidden"])


def test_a_fine_tune_starts_from_the_checkpoint_its_parents_iteration_selected(db, settings):
    from server.db.models import Iteration
    from worker.policies import finetune_start

    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        iteration = Iteration(index=1, config={})
        session.add(iteration)
        session.flush()
        parent = Policy(task="HandOver", seed=0, config={}, iteration_id=iteration.id)
        session.add(parent)
        session.flush()
        rows = []
        for step in (200, 400, 600):
            relative = f"policies/{parent.id}/checkpoints/iter_{step:06d}"
            store.path(relative).mkdir(parents=True)
            for name in ("model.safetensors", "state.json"):  # what makes a checkpoint folder complete
                (store.path(relative) / name).write_text("{}")
            rows.append(Checkpoint(policy_id=parent.id, step=step, path=relative))
        session.add_all(rows)
        session.flush()
        parent_id, middle = parent.id, rows[1]
        # Nothing selected yet: the parent's last checkpoint.
        session.commit()
        assert finetune_start(db, store, parent_id).name == "iter_000600"
        # The collection phase chose the middle one (e.g. the last that passed the keep threshold).
        iteration = session.get(Iteration, iteration.id)
        iteration.config = {
            "selected_checkpoints": {str(parent_id): {"checkpoint_id": middle.id, "step": 400}}
        }
        session.commit()
    assert finetune_start(db, store, parent_id) == store.path(f"policies/{parent_id}/checkpoints/iter_000400")
    # A selected checkpoint whose folder is gone is an error, not a silent start from another one.
    (store.path(f"policies/{parent_id}/checkpoints/iter_000400") / "state.json").unlink()
    store.path(f"policies/{parent_id}/checkpoints/iter_000400/model.safetensors").unlink()
    store.path(f"policies/{parent_id}/checkpoints/iter_000400").rmdir()
    with pytest.raises(RuntimeError, match="selected checkpoint .* is gone"):
        finetune_start(db, store, parent_id)


@pytest.mark.slow
def test_an_original_starts_from_its_pretrained_checkpoint_and_refuses_other_networks(db, settings):
    import shutil

    from worker.training.ppo.checkpoints import latest_checkpoint, load_agent

    store = ArtifactStore(settings.artifacts_dir)
    with db.session() as session:
        donor = Policy(task="HandOver", seed=0, config=TINY)
        session.add(donor)
        session.commit()
        donor_id = donor.id
    train_policy_row(db, store, donor_id)
    pretrained = store.path("pretrained/HandOver")
    shutil.copytree(latest_checkpoint(store.path(f"policies/{donor_id}")), pretrained)
    start = load_agent(pretrained)
    with db.session() as session:
        # One iteration of 0 lr: the policy keeps the pretrained weights, so its first checkpoint
        # is the donor's policy; a fresh random start would differ everywhere.
        frozen = TINY | {
            "total_iterations": 1,
            "checkpoint_every": 1,
            "learning_rate": 0.0,
            "adaptive_lr": False,
        }
        original = Policy(task="HandOver", seed=3, config=frozen | {"init_from": "pretrained/HandOver"})
        wider = Policy(
            task="HandOver",
            seed=4,
            config=TINY | {"actor_hidden": [64, 64], "init_from": "pretrained/HandOver"},
        )
        gone = Policy(task="HandOver", seed=5, config=TINY | {"init_from": "pretrained/Missing"})
        session.add_all([original, wider, gone])
        session.commit()
        original_id, wider_id, gone_id = original.id, wider.id, gone.id
    assert train_policy_row(db, store, original_id) == 1
    trained = load_agent(latest_checkpoint(store.path(f"policies/{original_id}")))
    for name, tensor in start.state_dict().items():
        assert np.allclose(trained.state_dict()[name].numpy(), tensor.numpy()), name
    with pytest.raises(ValueError, match=r"its actor_hidden is \(32, 32\), this policy's is \(64, 64\)"):
        train_policy_row(db, store, wider_id)
    with pytest.raises(RuntimeError, match="pretrained checkpoint 'pretrained/Missing' is gone"):
        train_policy_row(db, store, gone_id)
