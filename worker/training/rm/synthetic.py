"""Generated trajectories with a known preference (lower joint jerk wins), for tests and benches.

Not a synthetic teacher (those label stored trajectories through the API, SPEC 3); this is
the smallest stand-in that lets the RM be checked without simulation.
"""

from __future__ import annotations

import numpy as np

from worker.training.rm.windows import ACTION_DIM, JOINT_DIM, Choice, LabelledPair, Trajectory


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
