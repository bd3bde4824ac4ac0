"""Headless Chromium (Debian's, never a downloaded browser) driven by Playwright."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import h264_clip

__all__ = ["h264_clip"]  # the browser tests import it from here
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    tab = context.new_page()
    yield tab
    context.close()


@pytest.fixture
def shot():
    ARTIFACTS.mkdir(parents=True, exist_ok=True)

    def take(page, name: str) -> Path:
        path = ARTIFACTS / f"{name}.png"
        page.screenshot(path=str(path), full_page=True)
        return path

    return take
