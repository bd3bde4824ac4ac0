"""The simulation configs under docs/results/: each is a valid iteration (and simulation) with the
settings its page states."""

from __future__ import annotations

import json

import pytest


@pytest.mark.parametrize(
    ("name", "iterations"), [("study.json", 4), ("study-short.json", 2), ("study-finetune.json", 2)]
)
def test_the_study_configs_are_valid_simulations_whose_fine_tuning_keeps_the_final_std(name, iterations):
    from pathlib import Path

    from dexprefs.simulate import SimulationConfig
    from server.schemas.iterations import IterationCreate
    from worker.orchestrator import finetune_ppo_config
    from worker.training.ppo.config import config_for_task

    path = Path(__file__).resolve().parents[2] / "docs" / "results" / name
    study = SimulationConfig.load(path)
    body = IterationCreate.model_validate(study.iteration)
    originals = config_for_task(body.tasks[0], **body.ppo, seed=0)
    assert (originals.variant, originals.final_noise_std, originals.success_bonus) == ("diversity", 0.1, 1.0)
    merged = finetune_ppo_config(body.ppo, body.finetune_ppo)
    assert "env_steps" in merged and merged["env_steps"] == body.finetune_ppo["env_steps"]
    finetune = config_for_task(body.tasks[0], **merged, seed=0)
    assert finetune.variant == "none"  # the originals' diversity term is theirs alone
    # A schedule restarts at init_noise_std: the fine-tune must start where the originals ended,
    # at their final std or at its start checkpoint's own, on a schedule that does not restart.
    if finetune.noise_std_from_start:
        assert finetune.adaptive_lr and not finetune.anneal_lr and finetune.init_optimizer
    else:
        assert finetune.init_noise_std == finetune.final_noise_std == originals.final_noise_std
    assert finetune.total_iterations < originals.total_iterations and study.iterations == iterations
    assert len(study.teachers) == 2 and body.finetune == {"alpha": 0.2}
    # The paper's baselines at equal budget, when the study runs them: task reward only, the
    # RM-only objective at the paper's beta and reward engineering (actuator effort).
    arms = {arm.name: arm.finetune for arm in study.arms}
    baselines = {
        "task-only": {"variant": "task"}, "rm-only": {"variant": "kl_ablation", "beta": 20.0},
        "effort": {"variant": "reward_engineering"},
    }  # fmt: skip
    assert all(baselines[name] == finetune for name, finetune in arms.items()), arms
    # Seen and unseen as the paper split them; an unseen task never enters a train batch.
    import sim

    assert set(body.unseen_tasks) <= set(sim.UNSEEN_TASKS)
    assert set(body.tasks) - set(body.unseen_tasks) <= set(sim.SEEN_TASKS)


def test_the_smoke_and_acceptance_configs_are_valid_iterations():
    from pathlib import Path

    from dexprefs.simulate import SimulationConfig
    from server.schemas.iterations import IterationCreate

    results = Path(__file__).resolve().parents[2] / "docs" / "results"
    smoke = SimulationConfig.load(results / "smoke.json")
    IterationCreate.model_validate(smoke.iteration)
    acceptance = json.loads((results / "acceptance.json").read_text())
    body = IterationCreate.model_validate(acceptance["iteration"])
    # Its pretrained run is trained first (README); the test names the one its fixture trains.
    assert acceptance["pretrained"] == {"HandOver": "../../runs/competent-handover"}
    assert body.finetune == {"alpha": 0.2} and body.tasks == ["HandOver"]  # the paper's objective


@pytest.mark.parametrize(
    "name",
    [
        "acceptance.json",
        "competent.json",
        "smoke.json",
        "study-finetune.json",
        "study-short.json",
        "study.json",
    ],
)
def test_every_results_config_passes_the_apis_ppo_consistency_checks(name):
    from pathlib import Path

    from server.schemas.training_configs import finetune_ppo_config, ppo_consistency_problem

    path = Path(__file__).resolve().parents[2] / "docs" / "results" / name
    raw = json.loads(path.read_text())
    iteration = raw.get("iteration", raw)
    pretrained = set(raw.get("pretrained", {})) | set(iteration.get("originals_from", {}))
    ppo = iteration.get("ppo", {})
    finetunes = finetune_ppo_config(ppo, iteration.get("finetune_ppo", {}))
    for task in iteration["tasks"]:
        assert ppo_consistency_problem("ppo", task, ppo, task in pretrained) is None
        assert ppo_consistency_problem("finetune_ppo", task, finetunes, has_start=True) is None
