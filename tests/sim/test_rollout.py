"""The scripted rollout helper the demo uses."""

from __future__ import annotations

import numpy as np

import sim
from sim.rollout import scripted_rollout


def test_scripted_rollout_shapes_and_seeds() -> None:
    a = scripted_rollout("HandOver", seed=1, max_steps=40)
    m = sim.build_model("HandOver")
    h = len(a["reward"])
    assert 1 <= h <= 40
    assert a["joint_pos"].shape == (h, 2, 24) and a["actions"].shape == (h, 2, 20)
    assert a["qpos"].shape == (h, m.nq) and a["qvel"].shape == (h, m.nv)
    assert a["success"].dtype == np.bool_ and np.all(np.isfinite(a["reward"]))
    again = scripted_rollout("HandOver", seed=1, max_steps=40)
    for k in a:
        np.testing.assert_array_equal(a[k], again[k])
    other = scripted_rollout("HandOver", seed=2, max_steps=40)
    # Different seeds give visibly different hand motion (mean joint gap in [-1, 1] units).
    n = min(h, len(other["reward"]))
    assert np.mean(np.abs(a["joint_pos"][:n] - other["joint_pos"][:n])) > 0.1
    # The hands move within an episode.
    assert np.ptp(a["joint_pos"][:, 0], axis=0).max() > 0.3


def test_scripted_rollout_free_base_task_ends_at_reset() -> None:
    out = scripted_rollout("CatchUnderarm", seed=3, max_steps=200)
    assert len(out["reward"]) <= 75  # the episode length
    assert out["joint_pos"].shape[1:] == (2, 24)
