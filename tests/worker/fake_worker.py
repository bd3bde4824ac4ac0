"""A fake worker for the orchestrator tests: it plays the jobs the orchestrator sends by writing
the rows a real task would write, with no broker and no training."""

from __future__ import annotations

from sqlalchemy import select

from server.db.models import (
    Checkpoint,
    Iteration,
    Job,
    JobStatus,
    Label,
    Pair,
    Policy,
    RewardModel,
    Trajectory,
    VideoStatus,
)

CONFIG = {
    "tasks": ["HandOver", "CatchUnderarm"],
    "seeds_per_task": 2,
    "ppo": {"total_iterations": 4},
    "finetune_ppo": {"total_iterations": 2},
    "finetune": {"alpha": 0.2},
    "rollouts_per_checkpoint": 2,
    "pairs_per_batch": 6,
    "labels_per_pair": 1,
    "rm": {"max_steps": 10},
    "max_attempts": 2,
}


class Outbox(list):
    """Records ``(name, args)`` of each send, and the queue a send named (None: the task's) by job id."""

    def __init__(self):
        super().__init__()
        self.queues = {}

    def __call__(self, name, *args, queue=None):
        self.append((name, args))
        self.queues[args[1]] = queue

    def take(self):
        items = list(self)
        self.clear()
        return items


def make_iteration(db, config=CONFIG, parent_id=None, index=1) -> int:
    with db.session() as session:
        row = Iteration(index=index, parent_id=parent_id, status="created", config=config)
        session.add(row)
        session.commit()
        return row.id


def play(db, sent, *, kept=True, fail=(), success=None):
    """Do what the sent tasks would do; ``fail`` names kinds whose job fails instead; ``success``
    maps a checkpoint step to its evaluated success rate (none evaluated by default)."""
    for name, args in sent:
        target, job_id = args[0], args[1]
        with db.session() as session:
            job = session.get(Job, job_id)
            job.attempts += 1
            if name in fail:
                job.status, job.error = JobStatus.failed, f"RuntimeError: {name} broke"
                session.commit()
                continue
            if name == "ppo.train_policy":
                for step in (2, 4):
                    session.add(
                        Checkpoint(
                            policy_id=target,
                            step=step,
                            path=f"p/{target}/{step}",
                            kept=kept and step == 2,
                            success_rate=(success or {}).get(step),
                        )  # fmt: skip
                    )
            elif name == "sim.collect_trajectories":
                checkpoint = session.get(Checkpoint, target)
                policy = session.get(Policy, checkpoint.policy_id)
                for seed in range(args[2]):
                    session.add(
                        Trajectory(
                            task=policy.task, policy_id=policy.id, checkpoint_id=target, seed=seed,
                            length=30, n_hands=2, npz_path=f"t/{target}/{seed}.npz",
                            video_status=VideoStatus.pending,
                        )
                    )  # fmt: skip
            elif name == "sim.render_trajectory":
                session.get(Trajectory, target).video_status = VideoStatus.ready
            elif name == "rm.train":
                row = session.get(RewardModel, target)
                row.status, row.path = "ready", f"reward_models/{target}"
            job.status = JobStatus.succeeded
            session.commit()


def label_all(db, batch_id, labeler_id):
    with db.session() as session:
        for pair in session.scalars(select(Pair).where(Pair.batch_id == batch_id)):
            session.add(
                Label(
                    pair_id=pair.id, labeler_id=labeler_id, choice="left", left_trajectory_id=pair.trajectory_a_id,
                    preferred_trajectory_id=pair.trajectory_a_id, client_token=f"token-{pair.id}",
                )
            )  # fmt: skip
            pair.labels_missing = 0
        session.commit()


def phase_of(db, iteration_id):
    with db.session() as session:
        row = session.get(Iteration, iteration_id)
        return row.status, row.phase, row.error
