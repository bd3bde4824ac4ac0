"""The policies an iteration trains, created when it starts (docs/iterations.md).

Iteration 1 trains tasks x seeds from scratch (or from a pretrained checkpoint per task,
``originals_from``); a later one fine-tunes one child per parent policy
under the iteration's ``finetune_ppo`` settings and ``finetune`` reward, with the RM its config
names (``reward_model_id``) or else the parent iteration's. The child's kind follows the reward
(``FINETUNE_VARIANT_KIND``): a task-only or reward-engineering arm needs no RM.
"""

from __future__ import annotations

from server.db.base import utcnow
from server.db.models import FINETUNE_VARIANT_KIND, RM_VARIANTS, Policy, PolicyKind, RewardModelStatus
from server.repositories import iterations as repo
from server.schemas.training_configs import finetune_ppo_config
from worker.iteration_jobs import IterationFailed, Step

NAME_SUFFIX = {
    PolicyKind.rm_finetuned: "rm",
    PolicyKind.kl_ablation: "kl",
    PolicyKind.re_baseline: "re",
    PolicyKind.task_finetuned: "task",
}


def create_policies(step: Step) -> None:
    """Iteration 1: tasks x seeds, from scratch or from the task's ``originals_from`` checkpoint
    (recorded as the policy's ``init_from``). Later: one fine-tuned child per parent policy,
    starting from the checkpoint the parent iteration selected for the parent (see
    `worker.policies.finetune_start`), of the kind its ``finetune.variant`` makes, rewarded by
    :func:`server.repositories.iterations.finetuning_reward_model` (required by the RM variants)."""
    import sim

    iteration, config = step.iteration, step.config
    unknown = sorted(set(config["tasks"]) - set(sim.list_tasks()))
    if unknown:
        raise IterationFailed(f"unknown task(s) {', '.join(unknown)}; known: {', '.join(sim.list_tasks())}")
    ppo = dict(config.get("ppo", {}))
    if iteration.parent_id is None:
        pretrained = dict(config.get("originals_from") or {})
        for task in config["tasks"]:
            start = {"init_from": pretrained[task]} if task in pretrained else {}
            for seed in range(int(config["seeds_per_task"])):
                step.session.add(
                    Policy(
                        iteration_id=iteration.id,
                        task=task,
                        seed=seed,
                        kind=PolicyKind.original,
                        name=f"{task}-it{iteration.index}-s{seed}",
                        config={**ppo, **start},
                        created_at=utcnow(),
                    )
                )
        return
    finetune = dict(config.get("finetune", {}))
    variant = str(finetune.get("variant", "rm"))
    kind = FINETUNE_VARIANT_KIND[variant]
    reward_model = repo.finetuning_reward_model(step.session, iteration)
    ready = reward_model is not None and reward_model.status == RewardModelStatus.ready
    if variant in RM_VARIANTS and not ready:
        source = (
            f"reward model {config['reward_model_id']}"
            if config.get("reward_model_id") is not None
            else f"parent iteration {iteration.parent_id}"
        )
        raise IterationFailed(f"{source} has no ready reward model for finetune.variant {variant}")
    parents = [p for p in repo.policies_of(step.session, iteration.parent_id) if p.task in config["tasks"]]
    missing = sorted(set(config["tasks"]) - {p.task for p in parents})
    if missing:
        raise IterationFailed(
            f"parent iteration {iteration.parent_id} has no policies of {', '.join(missing)}"
        )
    for parent in parents:
        step.session.add(
            Policy(
                iteration_id=iteration.id,
                task=parent.task,
                seed=parent.seed,
                kind=kind,
                name=f"{parent.task}-it{iteration.index}-s{parent.seed}-{NAME_SUFFIX[kind]}",
                parent_id=parent.id,
                config={
                    **finetune_ppo_config(ppo, config.get("finetune_ppo", {})),
                    # Recorded for every variant: the RM that judges the policy's trajectories.
                    "reward_model_id": reward_model.id if reward_model is not None and ready else None,
                    "finetune": finetune,
                },
                created_at=utcnow(),
            )
        )
