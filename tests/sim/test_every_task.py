"""One walk over every registered task: reset, 100 random steps, shapes, finiteness, determinism, resets."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.registry import OPTIONAL_TASKS, SEEN_TASKS, TASKS, UNSEEN_TASKS

EXPECTED_DIMS = {
    "ShadowHand": (211, 20, 1),
    "HandOver": (398, 40, 2),
    "CatchUnderarm": (422, 52, 2),
    "CatchOver2Underarm": (422, 52, 2),
    "CatchAbreast": (422, 52, 2),
    "TwoCatchUnderarm": (446, 52, 2),
    "CatchUnderarmPen": (422, 52, 2),
    "CatchAbreastPen": (422, 52, 2),
    "TwoCatchAbreast": (446, 52, 2),
    "PushBlock": (428, 52, 2),
    "BlockStack": (428, 52, 2),
    "GraspAndPlace": (425, 52, 2),
    "GraspAndPlaceEgg": (425, 52, 2),
    "LiftUnderarm": (417, 52, 2),
    "Switch": (417, 52, 2),
    "DoorOpenOutward": (417, 52, 2),
    "DoorOpenInward": (417, 52, 2),
    "DoorCloseInward": (417, 52, 2),
    "Pen": (417, 52, 2),
    "Scissors": (417, 52, 2),
    "BottleCap": (420, 52, 2),
    "DoorCloseOutward": (417, 52, 2),
    "SwingCup": (417, 52, 2),
    "Kettle": (417, 52, 2),
    "ReOrientation": (422, 40, 2),
}

NO_RANDOM_RESET = {"ShadowHand", "Switch", "DoorCloseOutward", "ReOrientation", "Kettle", "SwingCup"}
"""Tasks without a reset that 100 random steps reach for sure: ShadowHand and ReOrientation (EL 600,
cubes that stay in the palms; their fall resets are tested in test_success.py and
test_re_orientation_task.py), Switch (the fork resets it on time-out only, after 125 steps;
test_articulated_tasks.py checks that), DoorCloseOutward (its reset is at ``fd ≥ 3``, twice the
other doors', which random base targets within its 0.5 m reach seldom carry a hand to;
test_articulated_tasks.py checks that it fires), Kettle and SwingCup (their only reset is the
bucket or the cup knocked off the table, which random steps do in 3 of 8 seeds within 100 steps,
after 42-96 steps: a chaotic event that other floating point would move; test_kettle_task.py and
test_swing_cup_task.py check the reset with the object placed off the table)."""

N_ENVS = 2
N_STEPS = 100


def test_registry_lists_the_ported_tasks() -> None:
    assert sim.list_tasks() == list(EXPECTED_DIMS)
    splits = (set(SEEN_TASKS), set(UNSEEN_TASKS), set(OPTIONAL_TASKS))
    assert set.union(*splits) == set(TASKS) and sum(map(len, splits)) == len(TASKS)
    # The paper's split (Ding et al., TASKS.md section 5): 17 seen tasks, 4 unseen.
    assert (len(SEEN_TASKS), len(UNSEEN_TASKS)) == (len(sim.SEEN_TASKS), len(sim.UNSEEN_TASKS)) == (17, 4)
    assert set(sim.UNSEEN_TASKS) == {
        "CatchAbreastPen",
        "CatchUnderarmPen",
        "TwoCatchAbreast",
        "GraspAndPlaceEgg",
    }
    assert (
        OPTIONAL_TASKS
        == ("DoorCloseOutward", "SwingCup", "Kettle", "ReOrientation")
        == tuple(sim.OPTIONAL_TASKS)
    )


def _run(task: str, seed: int) -> dict[str, np.ndarray]:
    env = sim.make(task, num_envs=N_ENVS, seed=seed)
    try:
        rng = np.random.default_rng(seed)
        obs0 = env.reset()
        out: dict[str, list[np.ndarray]] = {
            "obs": [obs0],
            "reward": [],
            "done": [],
            "truncated": [],
            "success": [],
        }
        for _ in range(N_STEPS):
            action = rng.uniform(-1.0, 1.0, (N_ENVS, env.act_dim)).astype(np.float32)
            obs, reward, done, info = env.step(action)
            assert obs.shape == (N_ENVS, env.obs_dim) and obs.dtype == np.float32
            assert reward.shape == (N_ENVS,) and reward.dtype == np.float32
            assert done.shape == (N_ENVS,) and done.dtype == np.bool_
            assert (
                info["joint_pos"].shape == (N_ENVS, env.n_hands, 24) and info["joint_pos"].dtype == np.float32
            )
            assert info["hand_actions"].shape == (N_ENVS, env.n_hands, 20)
            assert info["qpos"].shape == (N_ENVS, env.model.nq) and info["qpos"].dtype == np.float64
            assert info["qvel"].shape == (N_ENVS, env.model.nv)
            assert info["success"].dtype == np.bool_ and info["truncated"].dtype == np.bool_
            assert np.all(np.abs(info["joint_pos"]) <= 1.0)
            assert np.all(np.abs(info["hand_actions"]) <= 1.0)
            assert not info["unstable"].any()
            assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= 5.0)
            assert np.all(np.isfinite(reward))
            assert np.all(np.isfinite(info["qpos"])) and np.all(np.isfinite(info["qvel"]))
            assert not np.any(info["truncated"] & ~done)
            assert info["step_success"].dtype == np.bool_
            assert not np.any(info["step_success"] & ~info["success"])  # the latch holds every step's success
            out["obs"].append(obs)
            out["reward"].append(reward)
            out["done"].append(done)
            out["truncated"].append(info["truncated"])
            out["success"].append(info["success"])
        return {k: np.stack(v) for k, v in out.items()}
    finally:
        env.close()


@pytest.mark.parametrize("task", list(TASKS))
def test_every_task(task: str) -> None:
    obs_dim, act_dim, n_hands = EXPECTED_DIMS[task]
    env = sim.make(task, num_envs=N_ENVS, seed=0)
    assert (env.obs_dim, env.act_dim, env.n_hands) == (obs_dim, act_dim, n_hands)
    assert env.task_name == task and env.num_envs == N_ENVS
    assert env.episode_length == TASKS[task]().config.episode_length
    env.close()

    a = _run(task, seed=5)
    b = _run(task, seed=5)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{task}: {key} differs under the same seed")
    c = _run(task, seed=6)
    cfg = TASKS[task].default_config()
    if cfg.dof_noise or cfg.pos_noise or any(o.rotation != "none" for o in cfg.objects):
        assert not np.array_equal(a["obs"][0], c["obs"][0]), "another seed must give another start"
    else:  # the table and articulated tasks start every episode in the same pose, as upstream
        np.testing.assert_array_equal(a["obs"][0], c["obs"][0])
        assert not np.array_equal(a["obs"], c["obs"]), "another seed must give other random actions"

    # Resets trigger within 100 random steps for every task but those of NO_RANDOM_RESET.
    if task not in NO_RANDOM_RESET:
        assert a["done"].any(), f"{task}: no reset in {N_STEPS} random steps"
    # A done env's next observation is the first of a new episode: hand 0's last-action block is zero.
    # The observation the final step acted on holds actions unless it was itself an episode's first
    # (GraspAndPlace can reset after one step: its fingertips start 1.07 m from the cube, the fork's
    # reset is at 1.1 m).
    per_hand = {20: 211, 40: 187, 52: 199}[act_dim]
    n_act = act_dim // n_hands
    for t, i in np.argwhere(a["done"]):
        assert np.all(a["obs"][t + 1, i, per_hand - n_act : per_hand] == 0.0)
        if t > 0 and not a["done"][t - 1, i]:
            assert np.any(a["obs"][t, i, per_hand - n_act : per_hand] != 0.0)
