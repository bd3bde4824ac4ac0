from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import Pair, Policy, PolicyKind, Trajectory


def by_id(session: Session, trajectory_id: int) -> Trajectory | None:
    return session.get(Trajectory, trajectory_id)


def by_ids(session: Session, ids: Sequence[int]) -> dict[int, Trajectory]:
    rows = session.scalars(select(Trajectory).where(Trajectory.id.in_(set(ids)))).all()
    return {row.id: row for row in rows}


def add(session: Session, trajectory: Trajectory) -> Trajectory:
    session.add(trajectory)
    session.flush()
    return trajectory


def external_policy(session: Session, name: str, task: str) -> Policy:
    """The policy row for trajectories from outside the loop (uploads, demos), made on first use."""
    policy = session.scalars(
        select(Policy).where(Policy.name == name, Policy.task == task, Policy.kind == PolicyKind.external)
    ).first()
    if policy is None:
        policy = Policy(name=name, task=task, kind=PolicyKind.external, seed=0, config={})
        session.add(policy)
        session.flush()
    return policy


def in_pair(session: Session, pair_id: int) -> Pair | None:
    return session.get(Pair, pair_id)
