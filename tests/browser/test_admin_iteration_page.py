"""The iteration dashboard in headless Chromium: a running iteration's progress, live, beside its
report tables and plots. Screenshots: tests/artifacts/admin-iteration-report.png (full page),
admin-iteration-first.png (iteration 1 after a refused Evaluate)."""

from __future__ import annotations

import pytest

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import Pair
from tests.server.dashboard_rows import build_evaluated_iteration, label_pair

pytestmark = pytest.mark.browser

PHASE_VALUES = {  # phase -> (value, max) of its bar, from build_evaluated_iteration's job rows
    "training_policies": (4, 4),
    "collecting": (4, 4),
    "rendering": (8, 8),
    "labeling": (2, 4),
    "training_rm": (0, 1),
}


def _cells(row) -> list[str]:
    return [
        row.locator(f'td[data-col="{c}"]').inner_text()
        for c in ("policy_rm", "original", "not_sure", "labels")
    ]


def _images_loaded(page) -> None:
    page.wait_for_function(
        "() => document.images.length === 3 && [...document.images].every(i => i.complete && i.naturalWidth > 0)"
    )


def test_the_iteration_page_shows_progress_and_the_report(live_server, db, settings, make_user, page, shot):
    from playwright.sync_api import expect

    built = build_evaluated_iteration(db, ArtifactStore(settings.artifacts_dir))
    admin = make_user("admin", password="password-123")
    url = f"{live_server.url}/admin/iterations/{built.iteration_id}"
    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto(f"{live_server.url}/login?next=/admin/iterations/{built.iteration_id}")
    page.fill("#username", admin.username)
    page.fill("#password", "password-123")
    page.click("button[type=submit]")
    page.wait_for_url(url)

    for phase, (value, maximum) in PHASE_VALUES.items():
        row = page.locator(f'#phases tr[data-phase="{phase}"]')
        assert row.locator("progress").evaluate("p => [p.value, p.max]") == [value, maximum], phase
        expect(row.locator('[data-field="count"]')).to_have_text(f"{value} / {maximum}")
    expect(page.locator('#phases tr[data-phase="labeling"] [data-field="state"]')).to_have_text("active")
    expect(page.locator('#label-counts tr[data-batch="eval"] [data-field="count"]')).to_have_text("8 / 8")

    # Eval answers (EVAL_ANSWERS): HandOver f f o f (seen: iteration 1 labelled it), DoorOpen f o o n.
    preference = page.locator("#preference")
    assert _cells(preference.locator('tr[data-task="HandOver"]')) == ["75.0 %", "25.0 %", "0.0 %", "4"]
    assert _cells(preference.locator('tr[data-task="DoorOpen"]')) == ["25.0 %", "50.0 %", "25.0 %", "4"]
    assert _cells(preference.locator('tr[data-group="seen"]')) == ["75.0 %", "25.0 %", "0.0 %", "4"]
    assert _cells(preference.locator('tr[data-group="unseen"]')) == ["25.0 %", "50.0 %", "25.0 %", "4"]
    assert _cells(preference.locator('tr[data-group="total"]')) == ["50.0 %", "37.5 %", "12.5 %", "8"]
    expect(preference.locator('tr[data-task="HandOver"] th')).to_have_text("HandOver (seen)")

    success = page.locator("#success")
    for task, original, finetuned in (("HandOver", "50.0", "80.0"), ("DoorOpen", "30.0", "40.0")):
        row = success.locator(f'tr[data-task="{task}"]')
        expect(row.locator('td[data-col="original"]')).to_have_text(f"{original} ± 10.0 % (2 seeds)")
        expect(row.locator('td[data-col="finetuned"]')).to_have_text(f"{finetuned} ± 10.0 % (2 seeds)")
    expect(
        page.locator('#diversity tr[data-task="HandOver"][data-kind="original"] td[data-col="distance"]')
    ).to_have_text("3.25")
    _images_loaded(page)  # learning curves, consistency, one t-SNE

    # A label arrives: the bar moves at the next refresh, and the labels section follows.
    with db.session() as session:
        pair = session.get(Pair, built.train_pair_ids[1])
        label_pair(session, pair, built.labeler_ids[0], pair.trajectory_a_id, utcnow())
        session.commit()
    labeling = page.locator('#phases tr[data-phase="labeling"]')
    expect(labeling.locator('[data-field="count"]')).to_have_text("3 / 4", timeout=10_000)
    assert labeling.locator("progress").evaluate("p => [p.value, p.max]") == [3, 4]
    expect(page.locator('#label-counts tr[data-batch="train"] [data-field="count"]')).to_have_text(
        "3 / 4", timeout=10_000
    )
    expect(page.locator("#throughput-total strong")).to_have_text("11")
    _images_loaded(page)  # still there after the sections were swapped

    # Evaluate again: the same batch comes back (nothing new is made).
    page.click("#evaluate")
    expect(page.locator("#evaluate-result")).to_have_text(
        f"Eval batch #{built.eval_batch_id}: 8 pairs to label; analysis job #{_evaluate_job(db, built)}.",
    )
    page.evaluate("() => window.scrollTo(0, 0)")
    shot(page, "admin-iteration-report")

    # Iteration 1 trained originals only: Evaluate shows the 409's reason.
    page.goto(f"{live_server.url}/admin/iterations/{built.parent_id}")
    page.click("#evaluate")
    expect(page.locator("#evaluate-result")).to_contain_text("409: iteration")
    expect(page.locator("#evaluate-result")).to_contain_text("has no fine-tuned policies")
    shot(page, "admin-iteration-first")


def _evaluate_job(db, built) -> int:
    from sqlalchemy import select

    from server.db.models import Job

    with db.session() as session:
        return session.scalars(
            select(Job.id).where(Job.iteration_id == built.iteration_id, Job.kind == "iteration.evaluate")
        ).one()


def test_the_jobs_status_and_error_follow_the_server_render(live_server, db, make_user, page):
    """The jobs table, status and error are the template's markup only: a changed job, a new job
    and a failed iteration show up at the next refresh exactly as the server draws them."""
    from playwright.sync_api import expect

    from server.db.models import Iteration, Job, JobStatus

    admin = make_user("admin", password="password-123")
    with db.session() as session:
        config = {
            "tasks": ["HandOver"],
            "seeds_per_task": 2,
            "rollouts_per_checkpoint": 1,
            "pairs_per_batch": 1,
        }
        iteration = Iteration(index=1, status="running", phase="rendering", config=config)
        session.add(iteration)
        session.flush()
        jobs = [
            Job(kind="sim.render_trajectory", target_id=t, iteration_id=iteration.id, status=status)
            for t, status in ((1, JobStatus.succeeded), (2, JobStatus.running))
        ]
        session.add_all(jobs)
        session.commit()
        iteration_id, running_id = iteration.id, jobs[1].id
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    url = f"{live_server.url}/admin/iterations/{iteration_id}"
    page.goto(f"{live_server.url}/login?next=/admin/iterations/{iteration_id}")
    page.fill("#username", admin.username)
    page.fill("#password", "password-123")
    page.click("button[type=submit]")
    page.wait_for_url(url)
    expect(page.locator("#jobs-count")).to_have_text("(2)")
    expect(page.locator('[data-field="error"]')).to_be_hidden()
    rendering = page.locator('#phases tr[data-phase="rendering"]')
    expect(rendering.locator('[data-field="count"]')).to_have_text("1 / 2")

    page.evaluate("() => { document.querySelector('#jobs').parentElement.kept = true; }")  # the .scroll box
    reason = "MuJoCo said no. " * 25  # 400 characters: the template truncates it
    with db.session() as session:
        session.get(Job, running_id).status = JobStatus.succeeded
        session.add(Job(kind="sim.render_trajectory", target_id=3, iteration_id=iteration_id, status="failed",
                        error=reason, attempts=3))  # fmt: skip
        it = session.get(Iteration, iteration_id)
        it.status, it.error = "failed", "a render job failed"
        session.commit()

    expect(page.locator("#jobs-count")).to_have_text("(3)", timeout=10_000)
    expect(page.locator('[data-field="status"]')).to_have_text("failed", timeout=10_000)
    expect(page.locator('[data-field="error"]')).to_have_text("a render job failed")
    expect(page.locator('[data-field="error"]')).to_be_visible()
    expect(rendering.locator('[data-field="count"]')).to_have_text("2 / 3")  # one render job more
    assert rendering.locator("progress").get_attribute("aria-label") == "rendering: 2 of 3"
    expect(page.locator(f'#jobs tr[data-job="{running_id}"]')).to_have_class("job-succeeded")
    # The page now holds what the server renders, not a second drawing of it.
    served = page.evaluate(
        """async () => {
            const html = await (await fetch(location.pathname)).text();
            const fresh = new DOMParser().parseFromString(html, "text/html");
            return ["jobs", "jobs-count", "facts", "error"].map(
                (name) => fresh.querySelector(`[data-live="${name}"]`).outerHTML
                    === document.querySelector(`[data-live="${name}"]`).outerHTML);
        }"""
    )
    assert served == [True, True, True, True]
    assert page.evaluate("() => document.querySelector('#jobs').parentElement.kept === true")  # scroll stays
    failed = page.locator("#jobs tr.job-failed .message .error")
    assert failed.get_attribute("title") == reason
    assert failed.inner_text().endswith("...") and len(failed.inner_text()) <= 303
    assert errors == []
