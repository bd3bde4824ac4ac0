from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from worker.training.ppo import latest_checkpoint, load_checkpoint, train_policy

HERE = Path(__file__).parent


def _load_worker():  # type: ignore[no-untyped-def]
    import importlib.util

    spec = importlib.util.spec_from_file_location("ppo_resume_worker", HERE / "resume_worker.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_resume_after_sigkill_continues_at_the_saved_iteration(tmp_path: Path, toy_factory) -> None:  # type: ignore[no-untyped-def]
    run_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "resume_worker.py"), str(run_dir)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            ckpt = latest_checkpoint(run_dir)
            if ckpt is not None and load_checkpoint(ckpt, with_optimizer=False).iteration >= 6:
                break
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            time.sleep(0.05)
        else:
            pytest.fail("no checkpoint within 90 s")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL

    saved = load_checkpoint(latest_checkpoint(run_dir))  # type: ignore[arg-type]
    k = saved.iteration
    assert k >= 6 and k % 2 == 0

    worker = _load_worker()
    rows: list[dict[str, Any]] = []
    cfg = worker.config(k + 3)
    res = train_policy(cfg, run_dir, env_factory=toy_factory, on_metrics=rows.append)
    assert res.start_iteration == k + 1
    assert [r["iteration"] for r in rows] == [k + 1, k + 2, k + 3]
    assert rows[0]["global_step"] == (k + 1) * cfg.num_envs * cfg.rollout_steps
    assert latest_checkpoint(run_dir).name == f"iter_{k + 3:06d}"  # type: ignore[union-attr]

    # the resumed run continued the saved Adam state (its step count carries on)
    saved_adam = saved.optim["optimizer"]["state"]
    assert len(saved_adam) == len(list(res.agent.parameters()))
    steps_per_iteration = cfg.num_epochs * cfg.num_minibatches
    assert int(saved_adam[0]["step"]) == k * steps_per_iteration
    resumed = load_checkpoint(latest_checkpoint(run_dir))  # type: ignore[arg-type]
    assert int(resumed.optim["optimizer"]["state"][0]["step"]) == (k + 3) * steps_per_iteration
