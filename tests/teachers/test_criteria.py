"""Criteria against hand-computed arrays."""

from __future__ import annotations

import numpy as np
import pytest

from dexprefs.teachers.criteria import (
    FLEXION_INDEX,
    HAND_JOINTS,
    CriterionError,
    criteria,
    evaluate_criterion,
    register_criterion,
    resolve_criterion,
)


def arrays(joint_pos: np.ndarray, actions: np.ndarray | None = None) -> dict[str, np.ndarray]:
    horizon, hands = joint_pos.shape[:2]
    return {"joint_pos": joint_pos, "actions": np.zeros((horizon, hands, 20)) if actions is None else actions}


def test_joint_order_matches_the_simulator_when_it_is_installed():
    hands = pytest.importorskip("sim.hands")
    assert HAND_JOINTS == hands.HAND_JOINTS
    assert FLEXION_INDEX.tolist() == [[3, 4, 5], [7, 8, 9], [11, 12, 13], [16, 17, 18]]


def test_constant_velocity_and_constant_acceleration_have_zero_jerk():
    t = np.arange(20, dtype=float)[:, None, None]
    rng = np.random.default_rng(0)
    slope, curve, offset = (rng.uniform(-0.01, 0.01, (1, 2, 24)) for _ in range(3))
    assert np.allclose(evaluate_criterion("jerk", arrays(offset + slope * t)), 0.0)
    assert np.allclose(evaluate_criterion("jerk", arrays(offset + slope * t + curve * t**2)), 0.0, atol=1e-12)


def test_a_cubic_has_the_third_difference_six_c():
    t = np.arange(10, dtype=float)[:, None, None]
    c = np.linspace(-1e-3, 1e-3, 24)[None, None, :]
    q = np.concatenate([c * t**3, np.zeros((10, 1, 24))], axis=1)  # hand 1 still
    r = evaluate_criterion("jerk", arrays(q))
    # Third difference of c t^3 is 6c at every step; mean over both hands' 48 joints.
    expected = -np.sum((6 * c) ** 2) / 48
    assert r.shape == (10,) and np.allclose(r, expected)


def test_jerk_is_causal_so_an_rm_window_of_8_steps_holds_it():
    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, (30, 1, 24))
    full = evaluate_criterion("jerk", arrays(q))
    for end in range(7, 30):
        window = evaluate_criterion("jerk", arrays(q[end - 7 : end + 1]))
        assert window[-1] == pytest.approx(full[end])
    manual = -np.mean((q[10] - 3 * q[9] + 3 * q[8] - q[7]) ** 2)
    assert full[10] == pytest.approx(manual)
    assert full[0] == full[1] == full[2] == full[3]
    assert np.all(evaluate_criterion("jerk", arrays(q[:3])) == 0.0)


def test_joint_limit_margin():
    q = np.zeros((3, 2, 24))
    q[1] = 1.0
    q[2, :, :12] = -1.0  # half the joints at their lower limit, half centred
    assert evaluate_criterion("joint_limit_margin", arrays(q)).tolist() == pytest.approx([1.0, 0.0, 0.5])


def test_finger_spread():
    q = np.full((2, 1, 24), -1.0)  # all straight
    q[1, 0, FLEXION_INDEX[0]] = 1.0  # first finger fully curled, its neighbour straight
    r = evaluate_criterion("finger_spread", arrays(q))
    assert r.tolist() == pytest.approx([0.0, -1.0 / 3.0])
    q[:, 0, FLEXION_INDEX.ravel()] = 0.3  # all fingers equally half curled
    q[:, 0, 2] = 0.9  # abduction is not flexion
    assert np.allclose(evaluate_criterion("finger_spread", arrays(q)), 0.0)


def test_action_magnitude_and_the_mean_over_hands():
    actions = np.zeros((4, 2, 20))
    actions[:, 0] = 0.5
    r = evaluate_criterion("action_magnitude", arrays(np.zeros((4, 2, 24)), actions))
    assert r.tolist() == pytest.approx([-0.125] * 4)
    one_hand = {"joint_pos": np.zeros((4, 24)), "actions": np.full((4, 20), 0.5)}
    assert evaluate_criterion("action_magnitude", one_hand).tolist() == pytest.approx([-0.25] * 4)


def test_action_rate_is_the_squared_step_to_step_change_of_the_actions():
    actions = np.zeros((4, 2, 20))
    actions[2, 0] = 1.0  # one hand's targets jump up at step 2 and back at step 3
    r = evaluate_criterion("action_rate", arrays(np.zeros((4, 2, 24)), actions))
    # steps 1..3: changes 0, 1, -1 on one hand of two; step 0 repeats step 1
    assert r.tolist() == pytest.approx([0.0, 0.0, -0.5, -0.5])
    steady = np.full((5, 2, 20), 0.7)
    assert np.allclose(evaluate_criterion("action_rate", arrays(np.zeros((5, 2, 24)), steady)), 0.0)
    single = {"joint_pos": np.zeros((1, 24)), "actions": np.ones((1, 20))}
    assert evaluate_criterion("action_rate", single).tolist() == [0.0]


def test_register_and_module_function_specs():
    def stillness(a):
        return -np.abs(np.asarray(a["joint_pos"])).mean(axis=(1, 2))

    register_criterion("test_stillness", stillness)
    assert "test_stillness" in criteria() and criteria()[:5] == [
        "jerk",
        "joint_limit_margin",
        "finger_spread",
        "action_magnitude",
        "action_rate",
    ]
    assert evaluate_criterion("test_stillness", arrays(np.ones((2, 1, 24)))).tolist() == [-1.0, -1.0]
    with pytest.raises(CriterionError, match="already registered"):
        register_criterion("test_stillness", lambda a: a)
    spec = "dexprefs.teachers.criteria:action_magnitude"
    assert resolve_criterion(spec) is resolve_criterion("action_magnitude")
    with pytest.raises(CriterionError, match="unknown criterion 'smoothness'"):
        resolve_criterion("smoothness")
    with pytest.raises(CriterionError, match="cannot import"):
        resolve_criterion("no_such_module_xyz:fn")
    with pytest.raises(CriterionError, match="has no"):
        resolve_criterion("dexprefs.teachers.criteria:nothing_here")


def test_a_criterion_with_the_wrong_shape_or_arrays_is_refused():
    register_criterion("test_bad_shape", lambda a: np.zeros(3), replace=True)
    with pytest.raises(CriterionError, match=r"shape \(3,\), expected \(5,\)"):
        evaluate_criterion("test_bad_shape", arrays(np.zeros((5, 1, 24))))
    with pytest.raises(CriterionError, match="expected"):
        evaluate_criterion("jerk", {"joint_pos": np.zeros((5, 2, 23))})
    with pytest.raises(CriterionError, match="no 'actions'"):
        evaluate_criterion("action_magnitude", {"joint_pos": np.zeros((5, 2, 24))})


def test_the_teacher_package_imports_neither_torch_nor_mujoco_nor_the_server():
    import subprocess
    import sys

    code = (
        "import sys, dexprefs.teachers, dexprefs.teach_cli\n"
        "print(sorted({'torch', 'mujoco', 'sqlalchemy', 'server', 'sim'} & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"
