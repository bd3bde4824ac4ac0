"""Teachers in threads against a real server process, and ``dexprefs teach`` end to end."""

from __future__ import annotations

import threading

from sqlalchemy import func, select
from typer.testing import CliRunner

from dexprefs.teachers import Teacher, create_teacher_account, login, run_teacher
from server.db.models import Label, Pair, User

PASSWORD = "teacher-pass-1"


def test_two_teachers_in_threads_fill_a_batch_and_the_cli_runs_more(
    live_server, client, admin, make_batch, db
):
    batch_id, _pairs = make_batch(n_pairs=6, labels_per_pair=2)
    token = login(live_server.url, admin.username, admin.password)
    teachers = {
        "jerk-oracle": Teacher(criterion="jerk"),
        "spread-noisy": Teacher("finger_spread", beta=5.0, seed=2),
    }
    for name, teacher in teachers.items():
        assert create_teacher_account(live_server.url, token, name, PASSWORD, teacher)

    results = {}
    stop = threading.Event()

    def work(name: str) -> None:
        results[name] = run_teacher(
            live_server.url, name, PASSWORD, teachers[name], stop=stop, poll_seconds=0.05
        )

    threads = [threading.Thread(target=work, args=(name,)) for name in teachers]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert not any(thread.is_alive() for thread in threads)
    # A labeler labels a pair once, so with two labels wanted each teacher labels every pair.
    assert {name: s.posted for name, s in results.items()} == {"jerk-oracle": 6, "spread-noisy": 6}
    assert all(s.stopped == "empty" and s.errors == 0 for s in results.values())
    with db.session() as session:
        assert session.scalar(select(func.sum(Pair.labels_missing)).where(Pair.batch_id == batch_id)) == 0
        per_pair = session.execute(
            select(Label.pair_id, func.count(func.distinct(Label.labeler_id))).group_by(Label.pair_id)
        ).all()
        assert sorted(n for _pair, n in per_pair) == [2] * 6

    # The CLI: one account new, one reused; a third batch pair each.
    make_batch(n_pairs=3)
    env = {"DEXPREFS_ADMIN_PASSWORD": admin.password, "DEXPREFS_TEACHER_PASSWORD": PASSWORD}
    from dexprefs.cli import app

    args = ["teach", "--server", live_server.url, "--admin", admin.username]
    specs = ["-t", "name=jerk-oracle,criterion=jerk", "-t", "name=cli-myopic,noise=myopic+mistake,seed=4"]
    result = CliRunner().invoke(app, args + specs, env=env)
    assert result.exit_code == 0, result.output
    assert "reusing teacher account 'jerk-oracle'" in result.output
    assert "created teacher account 'cli-myopic'" in result.output
    assert "cli-myopic" in result.output and "empty" in result.output
    with db.session() as session:
        created = session.scalars(select(User).where(User.username == "cli-myopic")).one()
        assert created.profile == {"teacher": Teacher(eps=0.1, gamma=0.9, seed=4).to_profile()}
        assert session.scalar(select(func.sum(Pair.labels_missing))) == 0

    # The same name with other parameters is refused (exit 1, one line), nothing is labelled.
    changed = CliRunner().invoke(app, [*args, "-t", "name=cli-myopic,noise=oracle"], env=env)
    assert changed.exit_code == 1 and "other teacher parameters" in changed.output


def test_a_teacher_waits_for_a_pair_another_labeler_holds_before_it_calls_the_queue_empty(
    live_server, client, admin, make_user, make_batch
):
    """The queue is empty for this teacher only while a person holds the one pair (2 labels wanted):
    the server's Retry-After keeps the teacher asking; once the person answers, it labels the pair."""
    make_batch(n_pairs=1, labels_per_pair=2)
    person = make_user("labeler")
    held = client.get("/api/v1/pairs/next", headers=person.headers).json()
    token = login(live_server.url, admin.username, admin.password)
    assert create_teacher_account(live_server.url, token, "patient", PASSWORD, Teacher(criterion="jerk"))
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(
            stats=run_teacher(
                live_server.url, "patient", PASSWORD, Teacher(criterion="jerk"), poll_seconds=0.05
            )
        )
    )
    thread.start()
    thread.join(1.0)
    assert thread.is_alive(), "the teacher stopped while the person held the pair it may still label"
    answered = {"pair_id": held["pair_id"], "choice": "left", "client_token": "person-1"}
    assert client.post("/api/v1/labels", headers=person.headers, json=answered).status_code == 201
    thread.join(30)
    assert not thread.is_alive()
    stats = result["stats"]
    assert (stats.posted, stats.stopped, stats.errors) == (1, "empty", 0)
