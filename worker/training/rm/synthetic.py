"""Generated trajectories with a known preference, for tests and benches: lower joint jerk wins
(`jerk_labels`), or a linear reward on windows answered by labelers with known flip rates
(`flipped_linear_labels`).

Not a synthetic teacher (those label stored trajectories through the API, docs/teachers.md); this is
the smallest stand-in that lets the RM be checked without simulation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from worker.training.rm.windows import (
    ACTION_DIM,
    FRAME_DIM,
    JOINT_DIM,
    WINDOW,
    Choice,
    LabelledPair,
    PreferencePair,
    Trajectory,
    sliding_windows,
)


def smooth_trajectory(
    rng: np.random.Generator, length: int, n_hands: int = 1, noise: float = 0.05
) -> Trajectory:
    """Slow sinusoidal joint motion plus white noise of std ``noise`` (the jerk), clipped to [-1, 1].

    Finger actions follow the first 20 joints (position-target style) with their own noise.
    """
    t = np.arange(length, dtype=np.float64)[:, None, None]
    shape = (1, n_hands, JOINT_DIM)
    freq = rng.uniform(0.005, 0.03, shape)
    phase = rng.uniform(0, 2 * np.pi, shape)
    amp = rng.uniform(0.2, 0.5, shape)
    offset = rng.uniform(-0.3, 0.3, shape)
    jp = offset + amp * np.sin(2 * np.pi * freq * t + phase)
    jp = jp + noise * rng.standard_normal(jp.shape)
    act = jp[..., :ACTION_DIM] + noise * rng.standard_normal((length, n_hands, ACTION_DIM))
    return Trajectory(np.clip(jp, -1, 1).astype(np.float32), np.clip(act, -1, 1).astype(np.float32))


def mean_jerk(traj: Trajectory) -> float:
    """Mean squared third difference of the joint positions, per step and joint."""
    return float(np.mean(np.diff(traj.joint_pos, n=3, axis=0) ** 2))


def jerk_labels(
    rng: np.random.Generator,
    n_pairs: int,
    lengths: tuple[int, int] = (40, 120),
    n_hands: int = 1,
    noise: tuple[float, float] = (0.02, 0.5),
    tie_ratio: float = 1.0,
    id_prefix: str = "p",
) -> list[LabelledPair]:
    """``n_pairs`` labels of random pairs answered by the oracle "lower mean jerk wins".

    Noise std per trajectory is log-uniform in ``noise``; lengths uniform in ``lengths``
    (upper bound excluded). Pairs whose jerks differ by less than the factor ``tie_ratio``
    are answered ``not_sure`` (an ``equal`` teacher).
    """
    labels: list[LabelledPair] = []
    lo, hi = np.log(noise[0]), np.log(noise[1])
    for i in range(n_pairs):
        a, b = (
            smooth_trajectory(rng, int(rng.integers(*lengths)), n_hands, float(np.exp(rng.uniform(lo, hi))))
            for _ in range(2)
        )
        ja, jb = mean_jerk(a), mean_jerk(b)
        choice: Choice = "not_sure" if max(ja, jb) < tie_ratio * min(ja, jb) else ("a" if ja < jb else "b")
        labels.append(LabelledPair(f"{id_prefix}{i}", a, b, choice))
    return labels


@dataclass(frozen=True)
class LinearReward:
    """A ground-truth reward ``r*(w) = theta . w`` on windows; a trajectory's return is its mean
    over the trajectory's windows (all hands), so trajectories of any length compare."""

    theta: np.ndarray
    """float64 [M * 44], the window layout of the RM's input."""
    active: int
    """Frame features 0 .. active - 1 carry the reward; `feature_trajectory` leaves the rest at 0."""

    def true_return(self, traj: Trajectory) -> float:
        windows = sliding_windows(traj.frames(), len(self.theta) // FRAME_DIM).reshape(-1, len(self.theta))
        return float(np.mean(windows @ self.theta))


def random_linear_reward(rng: np.random.Generator, active: int = 6, window: int = WINDOW) -> LinearReward:
    """``theta``: a random sign per active feature, the same at every step of the window, over M."""
    per_frame = np.zeros(FRAME_DIM)
    per_frame[:active] = rng.choice([-1.0, 1.0], active)
    return LinearReward(theta=np.tile(per_frame, window) / window, active=active)


def feature_trajectory(
    rng: np.random.Generator, length: int, active: int, noise: float = 0.1, n_hands: int = 1
) -> Trajectory:
    """Random feature frames: features below ``active`` hold a per-trajectory level uniform in
    [-0.8, 0.8], the rest 0, all plus white noise of std ``noise``, clipped to [-1, 1]."""
    level = rng.uniform(-0.8, 0.8, (1, n_hands, FRAME_DIM))
    level[..., active:] = 0.0
    frames = np.clip(level + noise * rng.standard_normal((length, n_hands, FRAME_DIM)), -1, 1)
    frames = frames.astype(np.float32)
    return Trajectory(frames[..., :JOINT_DIM], frames[..., JOINT_DIM:])


def _distinct_pair(
    rng: np.random.Generator, reward: LinearReward, length: int, margin: float
) -> tuple[Trajectory, Trajectory, float]:
    """Two feature trajectories whose true returns differ by at least ``margin``, and that difference."""
    while True:
        a, b = (feature_trajectory(rng, length, reward.active) for _ in range(2))
        gap = reward.true_return(a) - reward.true_return(b)
        if abs(gap) >= margin:
            return a, b, gap


def flipped_linear_labels(
    rng: np.random.Generator,
    reward: LinearReward,
    n_pairs: int,
    flip_rates: Sequence[float],
    length: int = 16,
    margin: float = 0.3,
) -> list[LabelledPair]:
    """``n_pairs`` pairs, each answered once by every labeler u (``labeler = u``): the trajectory of
    higher true return, except on exactly ``round(flip_rates[u] * n_pairs)`` pairs drawn at random,
    where u answers the other. Pairs whose true returns differ by less than ``margin`` are not
    drawn (no labeler could tell them apart). Labels are ordered pair by pair, labeler by labeler."""
    flipped = [set(rng.permutation(n_pairs)[: round(rate * n_pairs)].tolist()) for rate in flip_rates]
    labels: list[LabelledPair] = []
    for i in range(n_pairs):
        a, b, gap = _distinct_pair(rng, reward, length, margin)
        truth: Choice = "a" if gap > 0 else "b"
        other: Choice = "b" if gap > 0 else "a"
        for u, flips in enumerate(flipped):
            labels.append(LabelledPair(i, a, b, other if i in flips else truth, labeler=u))
    return labels


def true_preferences(
    rng: np.random.Generator, reward: LinearReward, n_pairs: int, length: int = 16, margin: float = 0.0
) -> list[PreferencePair]:
    """Noiseless held-out pairs for accuracy against the truth: the higher true return is preferred."""
    out: list[PreferencePair] = []
    for i in range(n_pairs):
        a, b, gap = _distinct_pair(rng, reward, length, margin)
        out.append(PreferencePair(f"t{i}", a, b) if gap > 0 else PreferencePair(f"t{i}", b, a))
    return out
