"""Policy rows <-> the PPO trainer and trajectory collection (Alg. 1; docs/ppo.md).

Both functions are safe to run twice: training resumes from the policy's last checkpoint, metric
rows of re-run iterations are replaced, checkpoint rows are upserted by step, and a checkpoint's
trajectories are collected once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.artifacts import ArtifactStore, missing_checkpoint_files
from server.db.base import utcnow
from server.db.models import Checkpoint, Iteration, Policy, Trajectory, VideoStatus
from server.db.session import Database
from server.repositories import iterations as iterations_repo
from server.repositories import policies as policies_repo

Progress = Callable[[int, int], None]


def _json_safe(row: dict[str, Any]) -> dict[str, Any]:
    clean: dict[str, Any] = {}
    for key, value in row.items():
        if isinstance(value, float) and not math.isfinite(value):
            clean[key] = None
        elif isinstance(value, (str, int, float, bool)) or value is None:
            clean[key] = value
        elif hasattr(value, "item"):
            clean[key] = value.item()
        else:
            clean[key] = str(value)
    return clean


FINETUNE_KEYS = ("finetune", "reward_model_id")
"""Policy config keys that describe the fine-tuning reward."""
INIT_KEY = "init_from"
"""Policy config key of an original's pretrained starting checkpoint (a path in the artifact store).
Every key but these is a PPOConfig field."""


def _reward_hook(
    db: Database, store: ArtifactStore, policy: Policy, num_envs: int, init_from: Path | None
) -> Any:
    """The reward transform of a fine-tuned policy (eq. rm_obj1 and the two baselines), or None."""
    if "finetune" not in policy.config and "reward_model_id" not in policy.config:
        return None
    import sim
    from server.db.models import RewardModel, RewardModelStatus
    from worker.training.devices import torch_device
    from worker.training.finetune import FinetuneRewardConfig, PPORewardHook, make_reward_wrapper
    from worker.training.ppo.checkpoints import load_agent
    from worker.training.rm.export import load_reward_model

    finetune = FinetuneRewardConfig(**policy.config.get("finetune", {}))
    # The PPO networks' device: r_HF is computed beside them.
    device = torch_device(str(policy.config.get("device", "cpu")))
    reward_model = None
    if finetune.variant in ("rm", "kl_ablation"):
        rm_id = policy.config.get("reward_model_id")
        with db.session() as session:
            row = session.get(RewardModel, rm_id) if rm_id is not None else None
            if row is None or row.status != RewardModelStatus.ready or not row.path:
                raise RuntimeError(f"policy {policy.id} needs a ready reward model, got {rm_id!r}")
            rm_path = row.path
        reward_model = load_reward_model(store.path(rm_path), device=device)
    probe = sim.make(policy.task, num_envs=1)
    n_hands = probe.n_hands
    probe.close()
    wrapper = make_reward_wrapper(finetune, reward_model, n_envs=num_envs, n_hands=n_hands, device=device)
    reference = None
    if finetune.variant == "kl_ablation":
        if init_from is None:
            raise RuntimeError("kl_ablation needs a parent policy: its starting checkpoint is the reference")
        reference = load_agent(init_from).numpy_log_prob
    return PPORewardHook(wrapper, ref_log_prob_fn=reference)


def policy_run_dir(store: ArtifactStore, policy_id: int) -> Path:
    return store.path(f"policies/{policy_id}")


def finetune_start(db: Database, store: ArtifactStore, parent_id: int) -> Path:
    """The checkpoint a fine-tuned child starts from: the one its parent's iteration selected for
    collection (so the child starts from the very policy its Original trajectories show), else,
    for a parent whose iteration selected none, the parent's last checkpoint."""
    from worker.training.ppo.checkpoints import latest_checkpoint

    with db.session() as session:
        parent = session.get(Policy, parent_id)
        iteration = session.get(Iteration, parent.iteration_id) if parent and parent.iteration_id else None
        selected = (iteration.config or {}).get("selected_checkpoints", {}) if iteration else {}
        choice = selected.get(str(parent_id))
        if choice:
            row = session.get(Checkpoint, int(choice["checkpoint_id"]))
            if row is None or not row.path or not store.path(row.path).is_dir():
                # Starting elsewhere would compare the child with trajectories of another policy.
                raise RuntimeError(
                    f"parent policy {parent_id}: its selected checkpoint {choice['checkpoint_id']} is gone"
                )
            return store.path(row.path)
    last = latest_checkpoint(policy_run_dir(store, parent_id))
    if last is None:
        raise RuntimeError(f"parent policy {parent_id} has no checkpoint to fine-tune from")
    return last


def pretrained_start(store: ArtifactStore, policy: Policy) -> Path | None:
    """The checkpoint folder an original starts from (its ``init_from``), or None for random weights."""
    relative = policy.config.get(INIT_KEY)
    if relative is None:
        return None
    folder = store.path(str(relative))
    if missing_checkpoint_files(folder):
        raise RuntimeError(
            f"policy {policy.id}: its pretrained checkpoint {relative!r} is gone from the artifact store"
        )
    return folder


def finished_policies(db: Database, policy: Policy) -> list[int]:
    """Policies of the same set (iteration, task, kind) trained before this one: S of Alg. 1."""
    with db.session() as session:
        return policies_repo.earlier_in_set(session, policy)


def train_policy_row(
    db: Database, store: ArtifactStore, policy_id: int, progress: Progress | None = None
) -> int:
    """Train (or resume) the policy's PPO run; returns the last completed iteration."""
    from worker.training.ppo.checkpoints import latest_checkpoint, load_agent
    from worker.training.ppo.config import config_for_task
    from worker.training.ppo.trainer import train_policy

    with db.session() as session:
        policy = session.get(Policy, policy_id)
        if policy is None:
            raise ValueError(f"policy {policy_id} does not exist")
        session.expunge(policy)
    overrides = {k: v for k, v in policy.config.items() if k not in (*FINETUNE_KEYS, INIT_KEY)}
    config = config_for_task(policy.task, **{**overrides, "seed": policy.seed})
    init_from = (
        finetune_start(db, store, policy.parent_id)
        if policy.parent_id is not None
        else pretrained_start(store, policy)
    )
    reward_transform = _reward_hook(db, store, policy, config.num_envs, init_from)
    finished = []
    for other in finished_policies(db, policy):
        last = latest_checkpoint(policy_run_dir(store, other))
        if last is None:
            raise RuntimeError(
                f"policy {other} of the same set has no checkpoint yet (Alg. 1 trains them in order)"
            )
        finished.append(load_agent(last))

    def on_metrics(row: dict[str, Any]) -> None:
        with db.session() as session:
            policies_repo.record_metrics(session, policy_id, int(row["iteration"]), _json_safe(row))
            session.commit()

    def on_checkpoint(path: Path, evaluation: Any) -> None:
        step = int(path.name.split("_")[-1])
        relative = path.relative_to(store.root).as_posix()
        with db.session() as session:
            policies_repo.save_checkpoint(
                session,
                policy_id,
                step,
                relative,
                None if evaluation is None else float(evaluation.success_rate),
                None if evaluation is None else bool(evaluation.kept),
            )
            session.commit()

    result = train_policy(
        config,
        policy_run_dir(store, policy_id),
        finished=finished,
        reward_transform=reward_transform,
        init_from=init_from,
        on_metrics=on_metrics,
        on_progress=progress,
        on_checkpoint=on_checkpoint,
    )
    return result.iteration


def collect_checkpoint(
    db: Database, store: ArtifactStore, checkpoint_id: int, num_rollouts: int = 5, deterministic: bool = True
) -> list[int]:
    """Roll out a checkpoint ``num_rollouts`` times; one trajectory row (video pending) each.
    A checkpoint whose trajectories exist is not rolled out again; their ids are returned."""
    from worker.training.ppo.collect import collect_trajectories

    with db.session() as session:
        checkpoint = session.get(Checkpoint, checkpoint_id)
        if checkpoint is None:
            raise ValueError(f"checkpoint {checkpoint_id} does not exist")
        existing = [t.id for t in iterations_repo.trajectories_of_checkpoints(session, [checkpoint_id])]
        if existing:
            return existing
        policy = session.get(Policy, checkpoint.policy_id)
        assert policy is not None
        task, seed, path = policy.task, policy.seed, checkpoint.path
    folder = f"trajectories/checkpoint-{checkpoint_id}"
    rows = collect_trajectories(
        store.path(path),
        task,
        store.path(folder),
        num_rollouts=num_rollouts,
        deterministic=deterministic,
        seed=seed * 1000 + checkpoint_id,
        metadata={"checkpoint_id": checkpoint_id},
    )
    ids = []
    with db.session() as session:
        for row in rows:
            trajectory = Trajectory(
                task=task,
                policy_id=policy.id,
                checkpoint_id=checkpoint_id,
                seed=int(row["seed"]),
                length=int(row["length"]),
                n_hands=int(_n_hands(Path(row["path"]))),
                success=bool(row["success"]),
                episode_return=float(row["return"]),
                npz_path=Path(row["path"]).relative_to(store.root).as_posix(),
                video_status=VideoStatus.pending,
                created_at=utcnow(),
            )
            session.add(trajectory)
            session.flush()
            ids.append(trajectory.id)
        session.commit()
    return ids


def _n_hands(npz: Path) -> int:
    import numpy as np

    with np.load(npz) as arrays:
        return int(arrays["joint_pos"].shape[1])
