"""The /admin dashboard in headless Chromium: a running iteration's bars move as its jobs finish."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from server.db.models import Iteration, Job, JobStatus, Policy

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
LAUNCH_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


@pytest.mark.browser
@pytest.mark.slow
def test_the_dashboard_shows_a_running_iteration_and_refreshes(live_server, db, make_user):
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian chromium is missing: make test installs it (apt-get install chromium)")
    from playwright.sync_api import expect, sync_playwright

    admin = make_user("admin", password="password-123")
    with db.session() as session:
        config = {
            "tasks": ["HandOver"],
            "seeds_per_task": 2,
            "rollouts_per_checkpoint": 2,
            "pairs_per_batch": 3,
        }
        iteration = Iteration(index=1, status="running", phase="rendering", config=config)
        session.add(iteration)
        session.flush()
        policies = [Policy(iteration_id=iteration.id, task="HandOver", seed=s) for s in (0, 1)]
        session.add_all(policies)
        session.flush()
        done = JobStatus.succeeded
        for kind in ("ppo.train_policy", "sim.collect_trajectories"):
            session.add_all(
                Job(kind=kind, target_id=p.id, iteration_id=iteration.id, status=done) for p in policies
            )
        renders = [
            Job(kind="sim.render_trajectory", target_id=t, iteration_id=iteration.id, status=status)
            for t, status in zip(
                range(1, 5), (done, JobStatus.running, JobStatus.queued, JobStatus.queued), strict=True
            )
        ]
        session.add_all(renders)
        session.commit()
        pending_render = renders[1].id

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 480})
            page.goto(f"{live_server.url}/login?next=/admin")
            page.fill("#username", admin.username)
            page.fill("#password", "password-123")
            page.click("button[type=submit]")
            page.wait_for_url(f"{live_server.url}/admin")
            rendering = page.locator('[data-phase="rendering"]')
            expect(rendering).to_contain_text("1 / 4")
            expect(page.locator('[data-phase="training_policies"]')).to_contain_text("2 / 2")
            assert page.locator("progress").count() == 5

            with db.session() as session:
                session.get(Job, pending_render).status = done
                session.commit()
            expect(rendering).to_contain_text("2 / 4", timeout=10_000)  # the 3 s refresh
            assert rendering.locator("progress").get_attribute("max") == "4"
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "admin-iterations.png"), full_page=True)
        finally:
            browser.close()
