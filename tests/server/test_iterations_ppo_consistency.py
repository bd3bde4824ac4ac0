"""PPO settings that the worker would refuse once an iteration's jobs run are refused when the
iteration is created (422 naming the field), and only those: the API resolves each block as the
worker's ``config_for_task`` does, without importing the worker."""

from __future__ import annotations

import pytest

from server.db.models import Iteration
from server.schemas.training_configs import (
    PPO_CHECKED_DEFAULTS,
    ppo_consistency_problem,
    resolved_ppo_values,
)
from tests.server.test_iterations import BODY
from tests.server.test_iterations_pretrained import _checkpoint

REFUSED_ORIGINALS = {
    "ppo.anneal_lr: annealing needs adaptive_lr false, and the paper preset sets adaptive_lr true": {
        "anneal_lr": True
    },
    "ppo.anneal_lr: annealing needs adaptive_lr false, and it sets adaptive_lr true": {
        "preset": "cpu", "anneal_lr": True, "adaptive_lr": True,
    },
    "ppo.num_minibatches: 3 does not divide the 64 x 8 = 512 transitions": {"num_minibatches": 3},
    "ppo.num_minibatches: 4096 does not divide the 1 x 1 = 1 transitions": {
        "num_envs": 1, "rollout_steps": 1, "num_minibatches": 4096,
    },
    "ppo.lr_min: 0.1 is above lr_max 0.01": {"lr_min": 0.1, "lr_max": 0.01},
    "ppo.lr_min: 1e-05 is above lr_max 1e-06": {"lr_max": 1e-6},
    "ppo.noise_std_from_start: the HandOver originals start from scratch": {"noise_std_from_start": True},
}  # fmt: skip


@pytest.mark.parametrize("preset", ["paper", "cpu"])
def test_the_values_the_api_resolves_are_the_workers_for_every_task(preset):
    import sim
    from worker.training.ppo.config import PRESETS, config_for_task

    assert preset in PRESETS
    for task in sim.list_tasks():
        worker = config_for_task(task, preset)
        assert resolved_ppo_values(task, {"preset": preset}) == {
            field: getattr(worker, field) for field in PPO_CHECKED_DEFAULTS
        }, task
    # The task's overrides sit under the block: BlockStack's 8 minibatches, LiftUnderarm's 20 steps.
    assert resolved_ppo_values("BlockStack", {"num_minibatches": 2})["num_minibatches"] == 2
    assert resolved_ppo_values("LiftUnderarm", {})["rollout_steps"] == 20


def test_every_refused_block_is_one_the_worker_refuses_and_an_accepted_one_it_builds(tmp_path):
    import sim
    from worker.training.ppo.config import config_for_task
    from worker.training.ppo.trainer import train_policy

    for block in REFUSED_ORIGINALS.values():
        assert ppo_consistency_problem("ppo", "HandOver", block, has_start=False) is not None
        if block.get("noise_std_from_start"):
            # The config is fine; the trainer refuses a run from scratch before it steps an env.
            config = config_for_task("HandOver", **block, total_iterations=1)
            with pytest.raises(ValueError, match="noise_std_from_start needs a start checkpoint"):
                train_policy(config, tmp_path / "run", env_factory=_no_env)
        else:
            with pytest.raises(ValueError):
                config_for_task("HandOver", **block)
    accepted = [
        {},
        {"preset": "cpu", "anneal_lr": True},
        {"anneal_lr": True, "adaptive_lr": False},
        {"num_envs": 48, "num_minibatches": 3},
        {"adaptive_lr": True, "lr_min": 1e-6, "lr_max": 1e-4},
    ]
    for task in sim.list_tasks():
        for block in accepted:
            assert ppo_consistency_problem("ppo", task, block, has_start=False) is None, (task, block)
            config_for_task(task, **block)
    # BlockStack's own 8 minibatches: 64 x 8 divides, 36 x 8 = 288 too, 20 x 1 = 20 does not.
    assert ppo_consistency_problem("ppo", "BlockStack", {"num_envs": 20, "rollout_steps": 1}, False) == (
        "ppo.num_minibatches: 8 does not divide the 20 x 1 = 20 transitions of a BlockStack iteration "
        "(num_envs x rollout_steps)"
    )
    with pytest.raises(ValueError):
        config_for_task("BlockStack", num_envs=20, rollout_steps=1)
    # A fine-tune has a start: holding its std is what the field is for.
    assert ppo_consistency_problem("finetune_ppo", "HandOver", {"noise_std_from_start": True}, True) is None


def _no_env(*_args, **_kwargs):
    raise AssertionError("the trainer stepped an env before refusing the config")


def test_inconsistent_ppo_settings_are_refused_at_create_naming_the_field(client, admin, db):
    post = lambda body: client.post("/api/v1/iterations", headers=admin.headers, json=body)  # noqa: E731
    for needle, block in REFUSED_ORIGINALS.items():
        response = post(BODY | {"ppo": {"total_iterations": 4, **block}})
        assert response.status_code == 422, (block, response.text)
        assert response.json()["detail"].startswith(needle), response.text
    # The fine-tunes' settings are the originals' under finetune_ppo: checked already at iteration 1,
    # which carries them to the iterations that continue it.
    annealed = {"preset": "cpu", "anneal_lr": True, "total_iterations": 4}
    response = post(BODY | {"ppo": annealed, "finetune_ppo": {"adaptive_lr": True}})
    assert response.status_code == 422
    assert response.json()["detail"].startswith(
        "finetune_ppo.anneal_lr: annealing needs adaptive_lr false, and it sets adaptive_lr true for HandOver"
    )
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 0

    # What the study configs do: originals annealed, fine-tunes on the adaptive schedule.
    study = BODY | {
        "ppo": annealed,
        "finetune_ppo": {"adaptive_lr": True, "anneal_lr": False, "noise_std_from_start": True},
    }
    first = post(study)
    assert first.status_code == 202, first.text
    with db.session() as session:
        session.get(Iteration, first.json()["id"]).status = "done"
        session.commit()
    # A later iteration trains no originals, so only the fine-tunes' merge counts there.
    later = post(BODY | {"ppo": {"noise_std_from_start": True, "total_iterations": 4}})
    assert later.status_code == 202, later.text
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 2


def test_pretrained_originals_may_hold_their_start_std(client, admin, settings):
    _checkpoint(settings, "pretrained/HandOver")
    body = BODY | {
        "ppo": {"total_iterations": 4, "noise_std_from_start": True},
        "originals_from": {"HandOver": "pretrained/HandOver"},
    }
    response = client.post("/api/v1/iterations", headers=admin.headers, json=body)
    assert response.status_code == 202, response.text
    two_tasks = body | {"tasks": ["HandOver", "CatchUnderarm"]}
    response = client.post(
        "/api/v1/iterations", headers=admin.headers, json=two_tasks | {"from_scratch": True}
    )
    assert response.status_code == 422
    assert response.json()["detail"].startswith(
        "ppo.noise_std_from_start: the CatchUnderarm originals start from scratch"
    )
