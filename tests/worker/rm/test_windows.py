import numpy as np
import pytest

from worker.training.rm.windows import (
    FRAME_DIM,
    LabelledPair,
    PreferencePair,
    Trajectory,
    build_window_dataset,
    num_windows,
    padded_step_windows,
    pair_windows,
    sliding_windows,
    to_preference,
    to_preferences,
)


def _traj(length: int, n_hands: int = 1, start: float = 0.0) -> Trajectory:
    """Frame values encode (step, hand, feature) so windows can be checked by value."""
    t = np.arange(length, dtype=np.float32)[:, None, None]
    h = np.arange(n_hands, dtype=np.float32)[None, :, None]
    jp = start + t * 1000 + h * 100 + np.arange(24, dtype=np.float32)
    act = start + t * 1000 + h * 100 + 50 + np.arange(20, dtype=np.float32)
    return Trajectory(jp, act)


@pytest.mark.parametrize(
    ("h1", "h2", "n_hands", "expected"),
    [(20, 20, 1, 13), (20, 35, 1, 13), (600, 37, 2, 60), (8, 8, 1, 1), (7, 100, 2, 0), (100, 100, 2, 186)],
)
def test_window_counts(h1: int, h2: int, n_hands: int, expected: int) -> None:
    assert num_windows(h1, h2, n_hands) == expected
    pair = PreferencePair("p", _traj(h1, n_hands), _traj(h2, n_hands))
    w1, w2 = pair_windows(pair)
    assert w1.shape == w2.shape == (expected, 352)
    assert build_window_dataset([pair]).num_windows == expected


def test_window_layout_is_time_major_joints_then_actions() -> None:
    a, b = _traj(12, 2), _traj(10, 2, start=0.5)
    w1, w2 = pair_windows(PreferencePair("p", a, b))
    assert w1.shape == (3 * 2, 352)
    # row k * n_hands + hand is window k of that hand, in both arrays
    k, hand = 2, 1
    win = w1[k * 2 + hand].reshape(8, FRAME_DIM)
    np.testing.assert_array_equal(win[:, :24], a.joint_pos[k : k + 8, hand])
    np.testing.assert_array_equal(win[:, 24:], a.actions[k : k + 8, hand])
    np.testing.assert_array_equal(w2[k * 2 + hand].reshape(8, FRAME_DIM), b.frames()[k : k + 8, hand])


def test_dataset_windows_match_pair_windows_and_store_shared_trajectories_once() -> None:
    a, b, c = _traj(15, 2), _traj(11, 2, 0.25), _traj(30, 2, 0.75)
    pairs = [PreferencePair("p0", a, b), PreferencePair("p1", c, a), PreferencePair("p2", b, c, 0.5)]
    ds = build_window_dataset(pairs)
    w1, w2 = ds.windows()
    e1 = np.concatenate([pair_windows(p)[0] for p in pairs])
    e2 = np.concatenate([pair_windows(p)[1] for p in pairs])
    np.testing.assert_array_equal(w1, e1)
    np.testing.assert_array_equal(w2, e2)
    assert ds.frames.shape == ((15 + 11 + 30) * 2, FRAME_DIM)  # a, b, c once each
    np.testing.assert_array_equal(np.bincount(ds.pair_index), [8, 16, 8])
    np.testing.assert_array_equal(np.unique(ds.target[ds.pair_index == 2]), [0.5])
    assert ds.summary() == {"pairs": 3, "decisive_pairs": 2, "windows": 32}


def test_preferred_side_comes_from_the_choice_only() -> None:
    a, b = _traj(10), _traj(10, start=0.5)
    pa = to_preference(LabelledPair(1, a, b, "a"))
    pb = to_preference(LabelledPair(1, a, b, "b"))
    assert pa is not None and pb is not None
    assert pa.preferred is a and pa.other is b and pa.target == 1.0
    assert pb.preferred is b and pb.other is a and pb.target == 1.0
    with pytest.raises(ValueError, match="resolve left/right"):
        to_preference(LabelledPair(1, a, b, "left"))  # type: ignore[arg-type]


def test_not_sure_dropped_by_default_soft_on_request() -> None:
    a, b = _traj(10), _traj(10, start=0.5)
    labels = [LabelledPair(1, a, b, "a"), LabelledPair(2, a, b, "not_sure")]
    assert [p.pair_id for p in to_preferences(labels)] == [1]
    soft = to_preferences(labels, not_sure="soft")
    assert [(p.pair_id, p.target) for p in soft] == [(1, 1.0), (2, 0.5)]


def test_padded_step_windows_repeat_first_frame() -> None:
    frames = _traj(5, 2).frames()
    w = padded_step_windows(frames)
    assert w.shape == (5, 2, 352)
    win = w[2, 1].reshape(8, FRAME_DIM)  # window ending at t = 2 of hand 1
    expected_steps = [0, 0, 0, 0, 0, 0, 1, 2]
    np.testing.assert_array_equal(win, frames[expected_steps, 1])
    np.testing.assert_array_equal(sliding_windows(frames)[:0].shape, (0, 2, 352))


def test_trajectory_validation() -> None:
    with pytest.raises(ValueError, match="joint_pos"):
        Trajectory(np.zeros((5, 1, 23)), np.zeros((5, 1, 20)))
    with pytest.raises(ValueError, match="disagree"):
        Trajectory(np.zeros((5, 2, 24)), np.zeros((5, 1, 20)))
    with pytest.raises(ValueError, match="NaN"):
        Trajectory(np.full((5, 1, 24), np.nan), np.zeros((5, 1, 20)))
    with pytest.raises(ValueError, match="hands"):
        PreferencePair("p", _traj(10, 1), _traj(10, 2))
    t = Trajectory.from_mapping({"joint_pos": np.zeros((4, 2, 24)), "actions": np.ones((4, 2, 20))})
    assert t.joint_pos.dtype == np.float32 and (t.length, t.n_hands) == (4, 2)


def test_subset_and_bootstrap_keep_pairs_whole() -> None:
    pairs = [PreferencePair(f"p{i}", _traj(10 + i), _traj(12, start=0.5)) for i in range(4)]
    ds = build_window_dataset(pairs)
    sub = ds.subset(np.array([True, False, True, False]))
    assert sub.pair_ids == ("p0", "p2")
    np.testing.assert_array_equal(np.bincount(sub.pair_index), [3, 5])
    np.testing.assert_array_equal(
        sub.windows()[0], np.concatenate([pair_windows(pairs[i])[0] for i in (0, 2)])
    )
    boot = ds.resample_pairs(np.array([0, 2, 0, 1]))
    assert boot.pair_ids == ("p1", "p1", "p3")
    np.testing.assert_array_equal(np.bincount(boot.pair_index), [4, 4, 5])


def test_trajectories_with_the_same_key_are_stored_once() -> None:
    a1, a2 = _traj(15, 2), _traj(15, 2)
    a1 = Trajectory(a1.joint_pos, a1.actions, key="traj-1")
    a2 = Trajectory(a2.joint_pos, a2.actions, key="traj-1")  # loaded again for another pair
    b = Trajectory.from_mapping({"joint_pos": _traj(11, 2).joint_pos, "actions": _traj(11, 2).actions}, key=2)
    ds = build_window_dataset([PreferencePair("p0", a1, b), PreferencePair("p1", b, a2)])
    assert ds.frames.shape == ((15 + 11) * 2, FRAME_DIM)
    np.testing.assert_array_equal(ds.windows()[1][-8:], pair_windows(PreferencePair("p1", b, a2))[1][-8:])
