"""Repository functions the API's services moved their SQL into: the cases the service tests do not
reach (jobs of other iterations and statuses, leases of other labelers or expired ones)."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select

from server.db.base import utcnow
from server.db.models import Iteration, Job, JobStatus, Lease, Pair
from server.repositories import jobs as jobs_repo
from server.repositories import leases as leases_repo


def test_cancel_open_of_iteration_touches_only_its_queued_and_running_jobs(db):
    now = utcnow()
    with db.session() as session:
        mine, other = Iteration(index=1, config={}), Iteration(index=2, config={})
        session.add_all([mine, other])
        session.flush()
        statuses = [JobStatus.queued, JobStatus.running, JobStatus.succeeded, JobStatus.failed]
        jobs = [Job(kind="k", iteration_id=mine.id, status=s) for s in statuses]
        jobs.append(Job(kind="k", iteration_id=other.id, status=JobStatus.queued))
        session.add_all(jobs)
        session.flush()
        jobs_repo.cancel_open_of_iteration(session, mine.id, error="stop", now=now)
        session.commit()
        for job in jobs:
            session.refresh(job)
        assert [j.status for j in jobs] == [
            JobStatus.cancelled,
            JobStatus.cancelled,
            JobStatus.succeeded,
            JobStatus.failed,
            JobStatus.queued,
        ]
        assert [j.error for j in jobs[:2]] == ["stop", "stop"] and jobs[2].error is None
        assert jobs[0].finished_at == now and jobs[4].finished_at is None


def test_holds_trajectory_needs_the_labelers_own_unexpired_lease(db, make_batch, make_user):
    _, pairs = make_batch(n_pairs=2)
    ana, bo = make_user("labeler"), make_user("labeler")
    now = utcnow()
    (a, b), (_, c) = pairs  # c is only in the second pair
    with db.session() as session:
        pair = session.scalars(select(Pair).where(Pair.trajectory_a_id == a, Pair.trajectory_b_id == b)).one()
        session.add(
            Lease(
                pair_id=pair.id,
                labeler_id=ana.id,
                left_trajectory_id=a,
                expires_at=now + timedelta(minutes=5),
            )
        )
        session.commit()
        assert leases_repo.holds_trajectory(session, ana.id, a, now)
        assert leases_repo.holds_trajectory(session, ana.id, b, now)
        assert not leases_repo.holds_trajectory(session, ana.id, c, now)
        assert not leases_repo.holds_trajectory(session, bo.id, a, now)
        assert not leases_repo.holds_trajectory(session, ana.id, a, now + timedelta(minutes=6))
