"""Headless Chromium (Debian's, never a downloaded browser) driven by Playwright."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import av
import numpy as np
import pytest

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


def h264_clip(frames: int, fps: int = 30, size: tuple[int, int] = (160, 120), seed: int = 0) -> bytes:
    """A small H.264 MP4 (yuv420p, faststart) whose frames differ, so playback is visible."""
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 200, 3)
    # faststart rewrites the file to put the index first, so it needs a real file, not a buffer.
    path = Path(tempfile.mkdtemp()) / "clip.mp4"
    with av.open(str(path), mode="w", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        for i in range(frames):
            image = np.zeros((size[1], size[0], 3), np.uint8)
            image[:] = base
            x = int(i / max(frames - 1, 1) * (size[0] - 20))
            image[40:80, x : x + 20] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    data = path.read_bytes()
    shutil.rmtree(path.parent)
    return data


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
