"""A produced clip plays to its end in headless Chromium (Debian's /usr/bin/chromium via Playwright)."""

from __future__ import annotations

import functools
import http.server
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from sim.cameras import RenderConfig
from sim.render import reference_scene
from sim.video import VideoConfig, render_clip

PLAY = """async (src) => {
  const v = document.createElement('video');
  v.muted = true; v.preload = 'auto'; v.src = src;
  document.body.appendChild(v);
  return await new Promise((resolve) => {
    const timer = setTimeout(() => resolve({error: 'timeout', t: v.currentTime}), 30000);
    v.onended = () => { clearTimeout(timer); resolve({
      ended: v.ended, width: v.videoWidth, height: v.videoHeight, duration: v.duration,
      currentTime: v.currentTime,
      frames: v.getVideoPlaybackQuality ? v.getVideoPlaybackQuality().totalVideoFrames : null}); };
    v.onerror = () => { clearTimeout(timer); resolve({error: 'media error ' + (v.error && v.error.code)}); };
    v.play().catch((e) => { clearTimeout(timer); resolve({error: String(e)}); });
  });
}"""


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - signature of the base class
        pass


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path, dict[str, Any]]]:
    root = tmp_path_factory.mktemp("clips")
    m = reference_scene()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    qs = []
    for t in range(45):
        if t % 15 == 0:
            d.ctrl[:] = rng.uniform(*m.actuator_ctrlrange.T)
        for _ in range(8):
            mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
    cfg = RenderConfig(width=320, height=240, overlay="bar")
    infos = {
        "clip.mp4": render_clip(m, np.array(qs), root / "clip.mp4", config=cfg, video=VideoConfig(fps=30)),
        "clip.webm": render_clip(
            m, np.array(qs[:30]), root / "clip.webm", config=cfg, video=VideoConfig(fps=30)
        ),
    }
    handler = functools.partial(_Quiet, directory=str(root))
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}", root, infos
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.fixture(scope="module")
def page(served: tuple[str, Path, dict[str, Any]], browser: Any) -> Iterator[Any]:
    pg = browser.new_page()
    pg.goto(served[0] + "/")
    yield pg
    pg.close()


@pytest.mark.browser
@pytest.mark.parametrize("name", ["clip.mp4", "clip.webm"])
def test_chromium_plays_clip_to_the_end(
    page: Any, served: tuple[str, Path, dict[str, Any]], name: str
) -> None:
    info = served[2][name]
    res = page.evaluate(PLAY, f"/{name}")
    assert "error" not in res, res
    assert res["ended"] is True
    assert (res["width"], res["height"]) == (320, 240)
    assert res["duration"] == pytest.approx(info.duration_s, abs=1e-3)
    assert res["currentTime"] == pytest.approx(info.duration_s, abs=1e-3)
    assert 0 < res["frames"] <= info.num_frames
