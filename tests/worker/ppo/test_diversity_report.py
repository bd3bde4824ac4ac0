from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from worker.reports.diversity import (
    align_length,
    diversity_report,
    load_joint_pos,
    mean_pairwise_distance,
    trajectory_distance,
)


def test_align_length_interpolates_over_normalised_time() -> None:
    x = np.array([[0.0], [1.0], [2.0]])
    assert align_length(x, 5)[:, 0].tolist() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert align_length(np.ones((1, 2)), 4).shape == (4, 2)


def test_distance_of_constant_trajectories_is_hand_computed() -> None:
    a = np.zeros((30, 2, 24))
    b = np.full((50, 2, 24), 0.5)  # different length: aligned to L steps
    # each aligned step differs by 0.5 in 48 coordinates: sqrt(L * 48 * 0.25)
    assert trajectory_distance(a, b, length=10) == pytest.approx(math.sqrt(10 * 48 * 0.25))


def test_mean_pairwise_distance_uses_only_pairs_of_different_policies() -> None:
    a1, a2 = np.zeros((20, 2, 24)), np.zeros((25, 2, 24))
    b1 = np.full((40, 2, 24), 1.0)
    mean, pairs = mean_pairwise_distance([a1, a2, b1], ["p", "p", "q"], length=4)
    assert pairs == 2
    assert mean == pytest.approx(math.sqrt(4 * 48))
    nan, none = mean_pairwise_distance([a1, a2], ["p", "p"])
    assert none == 0 and math.isnan(nan)


def test_report_writes_tsne_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    trajs, ids = [], []
    for k in range(3):
        for _ in range(2):
            trajs.append(rng.normal(k, 0.1, size=(rng.integers(20, 40), 2, 24)))
            ids.append(f"policy{k}")
    paths = []
    for i, t in enumerate(trajs):
        np.savez(tmp_path / f"t{i}.npz", joint_pos=t)
        paths.append(tmp_path / f"t{i}.npz")
    loaded = load_joint_pos(paths)
    report = diversity_report(loaded, ids, png_path=tmp_path / "tsne.png", length=50, max_points=150)
    assert report["pairs"] == 12 and report["policies"] == 3 and report["trajectories"] == 6
    assert report["rms_step_distance"] == pytest.approx(report["mean_pairwise_distance"] / math.sqrt(50))
    png = Path(report["tsne_png"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 2000
