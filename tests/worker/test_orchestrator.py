"""The iteration state machine and the reaper, called directly: no broker, no training.

A fake worker plays the jobs the orchestrator sends by writing the rows a real task would write.
"""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select

from server.db.base import utcnow
from server.db.models import (
    Batch,
    Checkpoint,
    Iteration,
    Job,
    JobStatus,
    Pair,
    Policy,
    PolicyKind,
    RewardModel,
    Trajectory,
)
from tests.worker.fake_worker import CONFIG, Outbox, label_all, make_iteration, phase_of, play
from worker.orchestrator import advance_iteration, reap_stale_jobs, sample_pairs, tick


def test_a_first_iteration_goes_through_every_phase(db, make_user):
    send = Outbox()
    iteration_id = make_iteration(db)
    assert advance_iteration(db, iteration_id, send) == "training_policies"
    first = send.take()
    # Alg. 1: within a task one policy at a time; the two tasks side by side.
    assert [name for name, _ in first] == ["ppo.train_policy"] * 2
    assert advance_iteration(db, iteration_id, send) == "training_policies" and send == []  # idempotent
    play(db, first)
    advance_iteration(db, iteration_id, send)
    second = send.take()
    assert len(second) == 2 and {a[0] for _, a in second}.isdisjoint({a[0] for _, a in first})
    play(db, second, kept=False, success={2: 0.6, 4: 0.3})  # these two fall back to their best

    assert advance_iteration(db, iteration_id, send) == "collecting"
    collect = send.take()
    assert [name for name, _ in collect] == ["sim.collect_trajectories"] * 4 and all(
        a[2] == 2 and a[3] is True and a[4] is False for _, a in collect
    )
    with db.session() as session:
        row = session.get(Iteration, iteration_id)
        selected = row.config["selected_checkpoints"]
        policies = session.scalars(select(Policy).where(Policy.iteration_id == iteration_id)).all()
        steps = {p.id: selected[str(p.id)]["step"] for p in policies}
        kept = {p.id: selected[str(p.id)]["kept"] for p in policies}
        notes = session.scalars(select(Job.message).where(Job.kind == "sim.collect_trajectories")).all()
    assert sorted(steps.values()) == [2, 2, 2, 2] and sum(kept.values()) == 2
    assert sum(1 for n in notes if n and "fell back to its best evaluated one (step 2, success 0.6" in n) == 2
    play(db, collect)

    assert advance_iteration(db, iteration_id, send) == "rendering"
    renders = send.take()
    assert len(renders) == 8
    play(db, renders)

    assert advance_iteration(db, iteration_id, send) == "labeling" and send == []
    with db.session() as session:
        batch = session.scalars(select(Batch).where(Batch.iteration_id == iteration_id)).one()
        pairs = session.scalars(select(Pair).where(Pair.batch_id == batch.id)).all()
        owner = {t.id: (t.task, t.policy_id) for t in session.scalars(select(Trajectory))}
    assert len(pairs) == 6 and {p.task for p in pairs} == set(CONFIG["tasks"])
    for pair in pairs:  # same task, different policies
        (task_a, policy_a), (task_b, policy_b) = owner[pair.trajectory_a_id], owner[pair.trajectory_b_id]
        assert task_a == task_b == pair.task and policy_a != policy_b
    assert advance_iteration(db, iteration_id, send) == "labeling"  # waits for labels, one batch only

    label_all(db, batch.id, make_user("labeler").id)
    assert advance_iteration(db, iteration_id, send) == "training_rm"
    rm = send.take()
    assert [name for name, _ in rm] == ["rm.train"]
    play(db, rm)
    assert advance_iteration(db, iteration_id, send) == "done"
    assert phase_of(db, iteration_id) == ("done", "done", None)
    assert advance_iteration(db, iteration_id, send) == "done" and send == []


def test_the_next_iteration_fine_tunes_the_parents_policies_with_its_rm(db):
    send = Outbox()
    parent_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]})
    with db.session() as session:
        parent = session.get(Iteration, parent_id)
        parent.status, parent.phase = "done", "done"
        originals = [Policy(iteration_id=parent_id, task="HandOver", seed=s, config={}) for s in (0, 1)]
        rm = RewardModel(iteration_id=parent_id, status="ready", path="reward_models/1")
        session.add_all([*originals, rm])
        session.commit()
        original_ids, rm_id = [p.id for p in originals], rm.id

    child_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]}, parent_id=parent_id, index=2)
    advance_iteration(db, child_id, send)
    with db.session() as session:
        children = session.scalars(
            select(Policy).where(Policy.iteration_id == child_id).order_by(Policy.id)
        ).all()
    assert [c.parent_id for c in children] == original_ids
    assert all(c.kind == PolicyKind.rm_finetuned for c in children)
    assert children[0].config == {
        "total_iterations": 2, "reward_model_id": rm_id, "finetune": {"alpha": 0.2}
    }  # fmt: skip
    first = send.take()
    assert [(name, args[0]) for name, args in first] == [("ppo.train_policy", children[0].id)]
    play(db, first)
    advance_iteration(db, child_id, send)
    second = send.take()
    assert [(name, args[0]) for name, args in second] == [("ppo.train_policy", children[1].id)]
    play(db, second)
    assert advance_iteration(db, child_id, send) == "collecting"


def test_a_parent_without_a_ready_rm_fails_the_child_with_the_reason(db):
    parent_id = make_iteration(db)
    with db.session() as session:
        session.get(Iteration, parent_id).status = "done"
        session.commit()
    child_id = make_iteration(db, parent_id=parent_id, index=2)
    assert advance_iteration(db, child_id, Outbox()) is None
    status, _, error = phase_of(db, child_id)
    assert status == "failed" and "no ready reward model" in error


def test_a_failed_job_is_sent_again_then_fails_the_iteration_with_its_reason(db):
    send = Outbox()
    iteration_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]})
    advance_iteration(db, iteration_id, send)
    first = send.take()
    play(db, first, fail=("ppo.train_policy",))
    advance_iteration(db, iteration_id, send)
    assert send.take() == first  # attempt 2 of 2
    with db.session() as session:
        job = session.get(Job, first[0][1][1])
        assert job.status == JobStatus.queued and "attempt 1 failed: RuntimeError" in job.message
    play(db, first, fail=("ppo.train_policy",))
    advance_iteration(db, iteration_id, send)
    status, phase, error = phase_of(db, iteration_id)
    assert status == "failed" and phase == "training_policies"
    assert "after 2 attempt(s): RuntimeError: ppo.train_policy broke" in error
    assert send == []


def test_the_reaper_resends_a_job_whose_heartbeat_stopped_then_fails_it(db):
    send = Outbox()
    iteration_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]})
    advance_iteration(db, iteration_id, send)
    (name, args), = send.take()  # fmt: skip
    job_id = args[1]

    def claim(attempt, age_seconds):
        with db.session() as session:
            job = session.get(Job, job_id)
            job.status, job.attempts = JobStatus.running, attempt
            job.heartbeat_at = utcnow() - timedelta(seconds=age_seconds)
            session.commit()

    claim(1, 5)
    assert reap_stale_jobs(db, send, stale_seconds=60) == [] and send == []  # alive
    claim(1, 120)
    (reaped,) = reap_stale_jobs(db, send, stale_seconds=60)
    assert reaped.resent and send.take() == [(name, args)]
    with db.session() as session:
        assert session.get(Job, job_id).status == JobStatus.queued
    claim(2, 120)  # attempt 2 of 2 dies as well
    (reaped,) = reap_stale_jobs(db, send, stale_seconds=60)
    assert not reaped.resent and "worker lost: heartbeat stopped" in reaped.reason and send == []
    tick(db, send)
    status, _, error = phase_of(db, iteration_id)
    assert status == "failed" and "worker lost" in error


def test_the_reaper_resends_the_evaluation_of_a_done_iteration_not_jobs_of_a_cancelled_one(db):
    send = Outbox()
    done_id, cancelled_id = make_iteration(db), make_iteration(db, index=2)
    stale = utcnow() - timedelta(seconds=120)
    with db.session() as session:
        session.get(Iteration, done_id).status = "done"
        session.get(Iteration, cancelled_id).status = "cancelled"
        evaluation = Job(kind="iteration.evaluate", target_id=done_id, iteration_id=done_id)
        training = Job(kind="ppo.train_policy", target_id=1, iteration_id=cancelled_id)
        for job in (evaluation, training):
            job.status, job.attempts, job.heartbeat_at = JobStatus.running, 1, stale
            session.add(job)
        session.commit()
        evaluation_id, training_id = evaluation.id, training.id
    (reaped,) = reap_stale_jobs(db, send, stale_seconds=60)
    assert reaped.job_id == evaluation_id and reaped.resent
    assert send.take() == [("iteration.evaluate", (done_id, evaluation_id))]
    with db.session() as session:
        assert session.get(Job, evaluation_id).status == JobStatus.queued
        assert session.get(Job, training_id).status == JobStatus.running  # its iteration was cancelled


def test_a_job_still_queued_long_after_its_message_is_sent_again_once_per_period(db):
    """The sender can die between the commit that queued a job and the send (or the broker can
    lose the message): the row says queued forever unless the reaper sends it again."""
    send = Outbox()
    iteration_id = make_iteration(db, CONFIG | {"tasks": ["HandOver"]})
    advance_iteration(db, iteration_id, send)
    (lost,) = send.take()  # the message that never reached a worker
    job_id = lost[1][1]
    assert reap_stale_jobs(db, send, queued_seconds=600) == [] and send == []  # just sent

    later = utcnow() + timedelta(seconds=601)
    (reaped,) = reap_stale_jobs(db, send, queued_seconds=600, now=later)
    assert reaped.job_id == job_id and reaped.resent and "still queued 60" in reaped.reason
    assert send.take() == [lost]
    with db.session() as session:
        job = session.get(Job, job_id)
        assert job.status == JobStatus.queued and job.attempts == 0  # no attempt was made
        assert abs((job.queued_at - later).total_seconds()) < 1
    # Sent again once per period, not on every poll.
    assert reap_stale_jobs(db, send, queued_seconds=600, now=later + timedelta(seconds=30)) == []
    assert len(reap_stale_jobs(db, send, queued_seconds=600, now=later + timedelta(seconds=601))) == 1
    # A cancelled iteration's queued jobs stay as they are.
    with db.session() as session:
        session.get(Iteration, iteration_id).status = "cancelled"
        session.commit()
    send.take()
    assert reap_stale_jobs(db, send, queued_seconds=600, now=later + timedelta(seconds=3600)) == []
    assert send == []


def test_an_unknown_task_fails_the_iteration_before_any_job(db):
    send = Outbox()
    iteration_id = make_iteration(db, CONFIG | {"tasks": ["HandOver", "Juggle"]})
    advance_iteration(db, iteration_id, send)
    status, _, error = phase_of(db, iteration_id)
    assert status == "failed" and "unknown task(s) Juggle; known: " in error and send == []


def test_cancelled_iterations_are_left_alone(db):
    send = Outbox()
    iteration_id = make_iteration(db)
    with db.session() as session:
        session.get(Iteration, iteration_id).status = "cancelled"
        session.commit()
    assert advance_iteration(db, iteration_id, send) is None and send == []
    assert tick(db, send) == {}


def test_sample_pairs_spreads_over_tasks_and_never_pairs_a_policy_with_itself():
    rows = [(1, "A", 10), (2, "A", 10), (3, "A", 11), (4, "B", 20), (5, "B", 21), (6, "B", 21)]
    pairs = sample_pairs(rows, ["A", "B"], 10, seed=0)
    assert sorted(pairs) == [("A", 1, 3), ("A", 2, 3), ("B", 4, 5), ("B", 4, 6)]
    assert [t for t, _, _ in sample_pairs(rows, ["A", "B"], 3, seed=1)].count("A") == 2
    assert sample_pairs([(1, "A", 10), (2, "A", 10)], ["A"], 3, seed=0) == []


def test_sample_pairs_with_the_parent_pairs_new_with_old_but_never_old_with_old():
    new = [(1, "A", 10), (2, "A", 11)]
    old = [(7, "A", 20), (8, "A", 21), (9, "B", 22)]
    pairs = sample_pairs(new, ["A"], 100, seed=0, previous=old)
    assert sorted((a, b) for _, a, b in pairs) == [(1, 2), (1, 7), (1, 8), (2, 7), (2, 8)]
    assert sample_pairs(new, ["A"], 100, seed=0) == [("A", 1, 2)]


def test_a_fine_tune_budget_replaces_the_originals_budget_whatever_its_unit():
    from worker.orchestrator import finetune_ppo_config

    ppo = {"preset": "cpu", "env_steps": 2_000_000, "num_envs": 64}
    assert finetune_ppo_config(ppo, {"total_iterations": 50}) == {
        "preset": "cpu", "num_envs": 64, "total_iterations": 50
    }  # fmt: skip
    assert finetune_ppo_config({"total_iterations": 9}, {"env_steps": 512}) == {"env_steps": 512}
    assert finetune_ppo_config(ppo, {"learning_rate": 1e-4}) == {**ppo, "learning_rate": 1e-4}
    assert ppo == {"preset": "cpu", "env_steps": 2_000_000, "num_envs": 64}  # not mutated


def test_a_fine_tune_does_not_inherit_the_originals_diversity_variant_unless_it_names_one():
    from worker.orchestrator import finetune_ppo_config

    ppo = {"preset": "cpu", "variant": "diversity", "xi": 0.1}
    assert finetune_ppo_config(ppo, {"learning_rate": 3e-5}) == {
        "preset": "cpu",
        "xi": 0.1,
        "learning_rate": 3e-5,
    }
    assert finetune_ppo_config(ppo, {"variant": "entropy"})["variant"] == "entropy"
    assert ppo["variant"] == "diversity"  # not mutated


def test_select_checkpoint_prefers_the_last_kept_then_the_best_evaluated_then_the_last():
    from worker.orchestrator import select_checkpoint

    def checkpoints(*rows):
        return [Checkpoint(step=step, success_rate=rate, kept=kept) for step, rate, kept in rows]

    chosen, note = select_checkpoint(checkpoints((1, 0.9, True), (2, 0.95, True), (3, 0.99, False)))
    assert chosen.step == 2 and note is None
    # A run that peaked and then collapsed: its best, not its last; the latest among equal ones.
    chosen, note = select_checkpoint(
        checkpoints((1, 0.2, False), (2, 0.77, False), (3, 0.77, False), (4, 0.0, False))
    )
    assert chosen.step == 3 and "best evaluated one (step 3, success 0.77; last: step 4, success 0.0)" in note
    chosen, note = select_checkpoint(checkpoints((1, None, False), (2, None, False)))
    assert chosen.step == 2 and "was evaluated" in note


def test_pretrained_originals_record_their_starting_checkpoint(db):
    send = Outbox()
    config = CONFIG | {"originals_from": {"CatchUnderarm": "pretrained/CatchUnderarm"}}
    iteration_id = make_iteration(db, config)
    advance_iteration(db, iteration_id, send)
    with db.session() as session:
        policies = session.scalars(select(Policy).where(Policy.iteration_id == iteration_id)).all()
    starts = {(p.task, p.seed): p.config.get("init_from") for p in policies}
    assert starts == {
        ("HandOver", 0): None, ("HandOver", 1): None,
        ("CatchUnderarm", 0): "pretrained/CatchUnderarm", ("CatchUnderarm", 1): "pretrained/CatchUnderarm",
    }  # fmt: skip
    assert all(p.config["total_iterations"] == 4 for p in policies)  # each trains the ppo budget


def test_training_jobs_that_ask_for_cuda_go_to_the_gpu_queue_and_are_resent_there(db, make_user):
    send = Outbox()
    config = CONFIG | {"tasks": ["HandOver"], "pairs_per_batch": 2}  # two seeds, trained one after the other
    config |= {"ppo": {"total_iterations": 4, "device": "cuda"}, "rm": {"max_steps": 10, "device": "cuda:0"}}
    iteration_id = make_iteration(db, config)
    advance_iteration(db, iteration_id, send)
    ((name, args),) = train = send.take()
    assert name == "ppo.train_policy" and send.queues[args[1]] == "gpu"
    with db.session() as session:  # the worker trains with the policy's config, which says cuda
        assert session.get(Policy, args[0]).config["device"] == "cuda"

    # The reaper sends a lost GPU job to the GPU queue again.
    with db.session() as session:
        job = session.get(Job, args[1])
        job.status, job.attempts, job.heartbeat_at = JobStatus.running, 1, utcnow() - timedelta(seconds=120)
        session.commit()
    send.queues.clear()
    (reaped,) = reap_stale_jobs(db, send, stale_seconds=60)
    assert reaped.resent and send.take() == train and send.queues == {args[1]: "gpu"}

    play(db, train)
    advance_iteration(db, iteration_id, send)
    ((name, args),) = second = send.take()
    assert name == "ppo.train_policy" and send.queues[args[1]] == "gpu"
    play(db, second)
    advance_iteration(db, iteration_id, send)
    collect = send.take()
    assert [n for n, _ in collect] == ["sim.collect_trajectories"] * 2
    assert all(send.queues[a[1]] is None for _, a in collect)
    play(db, collect)
    advance_iteration(db, iteration_id, send)
    renders = send.take()
    assert renders and all(send.queues[a[1]] is None for _, a in renders)  # simulation stays on its queue
    play(db, renders)
    advance_iteration(db, iteration_id, send)
    with db.session() as session:
        batch = session.scalars(select(Batch).where(Batch.iteration_id == iteration_id)).one()
    label_all(db, batch.id, make_user("labeler").id)
    assert advance_iteration(db, iteration_id, send) == "training_rm"
    ((name, args),) = send.take()
    assert name == "rm.train" and send.queues[args[1]] == "gpu"


def test_training_jobs_without_a_cuda_device_keep_the_task_names_queue(db):
    send = Outbox()
    iteration_id = make_iteration(db, CONFIG | {"ppo": {"total_iterations": 4, "device": "cpu"}})
    advance_iteration(db, iteration_id, send)
    sent = send.take()
    assert [n for n, _ in sent] == ["ppo.train_policy"] * 2
    assert [send.queues[a[1]] for _, a in sent] == [None, None]


def test_ppo_jobs_whose_envs_step_on_a_cuda_warp_device_go_to_the_gpu_queue(db):
    """The networks on the CPU, the physics on CUDA: still a GPU job. Warp on the CPU is not."""
    send = Outbox()
    on_cuda = CONFIG | {"ppo": {"total_iterations": 4, "sim_backend": "warp"}}  # sim_device: cuda
    advance_iteration(db, make_iteration(db, on_cuda), send)
    sent = send.take()
    assert [n for n, _ in sent] == ["ppo.train_policy"] * 2
    assert [send.queues[a[1]] for _, a in sent] == ["gpu", "gpu"]
    on_cpu = CONFIG | {"ppo": {"total_iterations": 4, "sim_backend": "warp", "sim_device": "cpu"}}
    advance_iteration(db, make_iteration(db, on_cpu), send)
    sent = send.take()
    assert [send.queues[a[1]] for _, a in sent] == [None, None]


def test_an_unseen_task_is_trained_and_rolled_out_but_kept_out_of_the_train_batch(db):
    send = Outbox()
    unseen = CONFIG["tasks"][1]
    iteration_id = make_iteration(db, CONFIG | {"unseen_tasks": [unseen], "pairs_per_batch": 4})
    phase = advance_iteration(db, iteration_id, send)
    while phase != "labeling":
        play(db, send.take())
        phase = advance_iteration(db, iteration_id, send)
    with db.session() as session:
        owner = {t.id: t.task for t in session.scalars(select(Trajectory))}
        batch = session.scalars(select(Batch).where(Batch.iteration_id == iteration_id)).one()
        pairs = session.scalars(select(Pair).where(Pair.batch_id == batch.id)).all()
    # Its policies were trained and rolled out like the seen task's ...
    assert sorted(set(owner.values())) == sorted(CONFIG["tasks"])
    # ... but the batch (all the pairs the seen task has: 2 policies x 2 rollouts each) holds none of it.
    assert len(pairs) == 4 and {p.task for p in pairs} == {CONFIG["tasks"][0]}
    assert all(owner[p.trajectory_a_id] == owner[p.trajectory_b_id] == p.task for p in pairs)
