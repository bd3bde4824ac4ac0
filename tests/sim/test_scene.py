"""Scene composition: the packaged hand MJCF, two hands by MjSpec attach, timing, bases, markers."""

from __future__ import annotations

from xml.etree import ElementTree

import mujoco
import numpy as np
import pytest

import sim
from sim.hands import FINGER_ACTUATORS, MOUNT_EULER_XYZ, PHYSICS_DT, hand_asset_dir
from sim.registry import TASKS


def test_hand_model_comes_from_the_installed_wheel() -> None:
    d = hand_asset_dir()
    assert "site-packages" in str(d) or "dist-packages" in str(d)
    assert (d / "robot.xml").is_file() and (d / "shared.xml").is_file()
    mount = ElementTree.parse(d / "robot.xml").getroot().find("body")
    assert mount is not None and mount.get("name") == "robot0:hand mount"
    assert tuple(float(v) for v in mount.get("euler", "").split()) == MOUNT_EULER_XYZ


def test_hand_over_scene_counts_and_order() -> None:
    m = sim.build_model("HandOver")
    # 2 × 24 hand joints + egg free joint 7 + goal marker free joint 7
    assert (m.nq, m.nv, m.nu) == (62, 60, 40)
    assert m.ntendon == 8 and all(m.tendon(i).name.endswith("J1c") for i in range(m.ntendon))
    assert [m.actuator(i).name for i in range(20)] == [f"R/robot0:{a}" for a in FINGER_ACTUATORS]
    assert [m.actuator(i).name for i in range(20, 40)] == [f"L/robot0:{a}" for a in FINGER_ACTUATORS]
    assert m.opt.timestep == pytest.approx(PHYSICS_DT)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.all(m.body_gravcomp[m.body("R/robot0:forearm").id :] >= 0.0)
    assert m.body_gravcomp[m.body("R/robot0:palm").id] == 1.0


def test_hands_face_up_with_fingers_toward_each_other() -> None:
    m = sim.build_model("HandOver")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for prefix, y_palm, finger_dir in (("R/", -0.29, -1.0), ("L/", -0.71, 1.0)):
        palm = m.body(f"{prefix}robot0:palm").id
        rot = d.xmat[palm].reshape(3, 3)
        np.testing.assert_allclose(d.xpos[palm], [0.0, y_palm, 0.49], atol=1e-3)
        np.testing.assert_allclose(rot[:, 2], [0.0, finger_dir, 0.0], atol=1e-3)  # fingers along local z
        np.testing.assert_allclose(-rot[:, 1], [0.0, 0.0, 1.0], atol=1e-3)  # the palm faces local −y


def test_free_bases_have_six_actuated_joints() -> None:
    m = sim.build_model("CatchUnderarm")
    assert m.nu == 52
    for p in ("R/", "L/"):
        for axis in ("x", "y", "z", "rx", "ry", "rz"):
            act = m.actuator(f"{p}A_base_{axis}")
            assert m.actuator_trnid[act.id, 0] == m.joint(f"{p}base_{axis}").id
            assert m.actuator_forcerange[act.id, 1] > 0
    force = m.actuator_forcerange[m.actuator("R/A_base_x").id, 1]
    assert force == pytest.approx(1 / 60 * 0.05 * 1e5)  # Bi-DexHands' maximum for CatchUnderarm


@pytest.mark.parametrize("task", list(TASKS))
def test_goal_markers_never_collide(task: str) -> None:
    m = sim.build_model(task)
    for k in range(len(TASKS[task]().config.objects)):
        g = m.geom(f"goal{k}")
        assert g.contype[0] == 0 and g.conaffinity[0] == 0
        assert m.body_gravcomp[m.body(f"goal{k}").id] == 1.0


def test_fixed_base_hand_holds_still_and_goal_marker_stays() -> None:
    env = sim.make("HandOver", num_envs=1, seed=0)
    g = env.task.goal_qadr[0]
    goal0 = env.state.qpos[0, g : g + 7].copy()
    mount0 = env.state.sensordata[0, env.task.s_mount_pos[0]].copy()
    for _ in range(30):
        env.step(np.zeros((1, 40)))
    np.testing.assert_allclose(env.state.qpos[0, g : g + 7], goal0, atol=1e-9)
    np.testing.assert_allclose(env.state.sensordata[0, env.task.s_mount_pos[0]], mount0, atol=1e-9)
    env.close()


def test_free_base_follows_its_target() -> None:
    env = sim.make("CatchUnderarm", num_envs=1, seed=0)
    a = np.zeros((1, 52))
    a[0, 2] = 0.5  # hand 0 up by 0.05 m
    mount0 = env.state.sensordata[0, env.task.s_mount_pos[0]].copy()
    for _ in range(60):
        env.step(a)
    lift = env.state.sensordata[0, env.task.s_mount_pos[0]] - mount0
    np.testing.assert_allclose(lift, [0.0, 0.0, 0.05], atol=5e-3)
    env.close()


def test_unknown_task_lists_known_names() -> None:
    with pytest.raises(ValueError, match="known tasks: ShadowHand, HandOver"):
        sim.make("Nope")
    with pytest.raises(ValueError, match="CatchUnderarm"):
        sim.build_model("Nope")


def test_bad_actions_raise() -> None:
    env = sim.make("CatchUnderarm", num_envs=2, seed=0)
    with pytest.raises(ValueError, match=r"\(2, 52\)"):
        env.step(np.zeros((2, 40)))
    bad = np.zeros((2, 52))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    env.close()
