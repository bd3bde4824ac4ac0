"""The iteration dashboard in headless Chromium: a running iteration's progress, live, beside its
report tables and plots. Screenshots: tests/artifacts/admin-iteration-report.png (full page),
admin-iteration-first.png (iteration 1 after a refused Evaluate)."""

from __future__ import annotations

import pytest

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import Pair
from tests.server.test_report_plots import _label, build_evaluated_iteration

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
        _label(session, pair, built.labeler_ids[0], pair.trajectory_a_id, utcnow())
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
    expect(page.locator("#evaluate-result")).to_contain_text("no rm_finetuned policies")
    shot(page, "admin-iteration-first")


def _evaluate_job(db, built) -> int:
    from sqlalchemy import select

    from server.db.models import Job

    with db.session() as session:
        return session.scalars(
            select(Job.id).where(Job.iteration_id == built.iteration_id, Job.kind == "iteration.evaluate")
        ).one()
