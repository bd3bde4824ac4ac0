import numpy as np
import pytest
import torch

from worker.training.finetune import (
    FinetuneRewardConfig,
    KLAblationReward,
    PPORewardHook,
    RewardEngineering,
    RewardInputs,
    RMReward,
    RunningMagnitude,
    make_reward_wrapper,
)
from worker.training.rm.model import RewardModel, step_rewards
from worker.training.rm.synthetic import smooth_trajectory


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)


def test_c_tracks_task_reward_magnitude() -> None:
    gen = torch.Generator().manual_seed(0)
    tracker = RunningMagnitude(decay=0.99)
    for _ in range(20):
        tracker.update(-3.0 + 0.5 * torch.randn(256, generator=gen))
    assert tracker.value == pytest.approx(3.0, abs=0.05)  # bias-corrected: right from the start
    for _ in range(1000):  # the task reward grows and changes sign
        tracker.update(8.0 + 0.5 * torch.randn(256, generator=gen))
    assert tracker.mean == pytest.approx(8.0, abs=0.05) and tracker.value == pytest.approx(8.0, abs=0.05)
    first = RunningMagnitude(0.99)
    first.update(torch.tensor([2.0, 4.0]))
    assert first.value == pytest.approx(3.0)


def test_rm_reward_is_rm_obj1_with_running_c() -> None:
    model = RewardModel().eval()
    rng = np.random.default_rng(0)
    n_envs, horizon = 3, 12
    trajs = [smooth_trajectory(rng, horizon, 2, 0.1) for _ in range(n_envs)]
    expected_hf = torch.stack([step_rewards(model, t.joint_pos, t.actions) for t in trajs], dim=1)  # [H, N]
    wrapper = make_reward_wrapper(FinetuneRewardConfig(), model, n_envs=n_envs, n_hands=2)
    assert isinstance(wrapper, RMReward)
    tracker = RunningMagnitude(0.99)
    for t in range(horizon):
        r_task = torch.tensor([1.0, -2.0, 4.0]) * (1 + t)
        tracker.update(r_task)
        r = wrapper(
            RewardInputs(
                r_task=r_task,
                joint_pos=torch.from_numpy(np.stack([tr.joint_pos[t] for tr in trajs])),
                hand_actions=torch.from_numpy(np.stack([tr.actions[t] for tr in trajs])),
                done=torch.zeros(n_envs, dtype=torch.bool),
            )
        )
        torch.testing.assert_close(r, r_task + 0.2 * tracker.value * expected_hf[t], rtol=0, atol=1e-5)
    assert wrapper.c == pytest.approx(tracker.value)
    assert set(wrapper.stats()) >= {"c", "r_hf", "r_task", "reward"}


def test_fixed_c_when_not_adaptive() -> None:
    model = RewardModel().eval()
    wrapper = make_reward_wrapper(
        FinetuneRewardConfig(alpha=0.5, adaptive_c=False), model, n_envs=2, n_hands=1
    )
    jp, act = torch.zeros(2, 1, 24), torch.zeros(2, 1, 20)
    r = wrapper(RewardInputs(r_task=torch.full((2,), 100.0), joint_pos=jp, hand_actions=act))
    with torch.no_grad():
        r_hf = model(torch.zeros(352))
    torch.testing.assert_close(r, 100.0 + 0.5 * r_hf.expand(2), rtol=0, atol=1e-5)


def test_kl_ablation_is_rm_obj2() -> None:
    model = RewardModel().eval()
    wrapper = make_reward_wrapper(FinetuneRewardConfig(variant="kl_ablation"), model, n_envs=2, n_hands=1)
    assert isinstance(wrapper, KLAblationReward)
    jp, act = torch.full((2, 1, 24), 0.3), torch.full((2, 1, 20), -0.1)
    log_p, ref = torch.tensor([-1.0, -2.0]), torch.tensor([-1.5, -1.0])
    r = wrapper(
        RewardInputs(
            r_task=torch.tensor([5.0, 7.0]), joint_pos=jp, hand_actions=act, log_prob=log_p, ref_log_prob=ref
        )
    )
    with torch.no_grad():
        r_hf = model(torch.cat([jp, act], -1).repeat(1, 1, 8)).mean(-1)
    torch.testing.assert_close(r, r_hf - 20.0 * torch.tensor([0.5, -1.0]), rtol=0, atol=1e-5)
    assert wrapper.c == pytest.approx(6.0)  # task reward tracked, not optimised
    with pytest.raises(ValueError, match="ref_log_prob"):
        wrapper(RewardInputs(r_task=torch.zeros(2), joint_pos=jp, hand_actions=act, log_prob=log_p))


def test_reward_engineering_penalty() -> None:
    tau = torch.tensor([[1.0, -2.0], [0.5, 0.0]])
    qdot = torch.tensor([[3.0, 1.0], [-4.0, 2.0]])
    fixed = make_reward_wrapper(FinetuneRewardConfig(variant="reward_engineering", task_reward_scale=10.0))
    assert isinstance(fixed, RewardEngineering)
    r = fixed(RewardInputs(r_task=torch.tensor([1.0, 1.0]), torques=tau, qvel=qdot))
    # ||tau||^2 = (5, 0.25), tau . qdot = (1, -2): r = 1 - 10 * (0.01 * ||tau||^2 + 0.02 * tau . qdot)
    torch.testing.assert_close(r, torch.tensor([1 - 10 * (0.05 + 0.02), 1 - 10 * (0.0025 - 0.04)]))
    adaptive = make_reward_wrapper(FinetuneRewardConfig(variant="reward_engineering"))
    r = adaptive(RewardInputs(r_task=torch.tensor([-4.0, -4.0]), torques=tau, qvel=qdot))
    torch.testing.assert_close(r, -4.0 - 4.0 * torch.tensor([0.07, 0.0025 - 0.04]))  # scale = c = 4


def test_task_variant_and_missing_inputs() -> None:
    plain = make_reward_wrapper(FinetuneRewardConfig(variant="task"))
    torch.testing.assert_close(
        plain(RewardInputs(r_task=torch.tensor([1.5, -2.0]))), torch.tensor([1.5, -2.0])
    )
    assert plain.c == pytest.approx(0.25)
    with pytest.raises(ValueError, match="reward_model"):
        make_reward_wrapper(FinetuneRewardConfig(variant="rm"))
    rm = make_reward_wrapper(FinetuneRewardConfig(), RewardModel(), n_envs=2, n_hands=1)
    with pytest.raises(ValueError, match="joint_pos"):
        rm(RewardInputs(r_task=torch.zeros(2)))


def test_ppo_hook_matches_the_wrapper_and_resets_after_done() -> None:
    """The PPO trainer's reward_transform shape: reset(done) is called after each step."""
    model = RewardModel().eval()
    rng = np.random.default_rng(3)
    ep_a, ep_b, ep_c = (smooth_trajectory(rng, h, 1, 0.1) for h in (4, 6, 10))
    jp = [np.concatenate([ep_a.joint_pos, ep_b.joint_pos]), ep_c.joint_pos]  # env 0 resets after step 3
    act = [np.concatenate([ep_a.actions, ep_b.actions]), ep_c.actions]
    expected_hf = torch.stack(
        [
            torch.cat([step_rewards(model, e.joint_pos, e.actions) for e in (ep_a, ep_b)]),
            step_rewards(model, ep_c.joint_pos, ep_c.actions),
        ],
        dim=1,
    )
    wrapper = make_reward_wrapper(FinetuneRewardConfig(), model, n_envs=2, n_hands=1)
    hook = PPORewardHook(wrapper)
    tracker = RunningMagnitude(0.99)
    for t in range(10):
        task = np.array([1.0, 3.0], dtype=np.float32)
        info = {"joint_pos": np.stack([jp[0][t], jp[1][t]]), "hand_actions": np.stack([act[0][t], act[1][t]])}
        r = hook(task, info, np.zeros((2, 5)), np.zeros((2, 3)), lambda o, a: np.zeros(2))
        tracker.update(torch.from_numpy(task))
        expected = task + 0.2 * tracker.value * expected_hf[t].numpy()
        np.testing.assert_allclose(r, expected, rtol=0, atol=1e-5)
        hook.reset(np.array([t == 3, False]))
    assert wrapper.state_dict()["count"] == 10


def test_ppo_hook_kl_ablation_uses_both_log_prob_functions() -> None:
    wrapper = make_reward_wrapper(FinetuneRewardConfig(variant="kl_ablation", beta=2.0), RewardModel(), 2, 1)
    with pytest.raises(ValueError, match="ref_log_prob_fn"):
        PPORewardHook(wrapper)
    hook = PPORewardHook(wrapper, ref_log_prob_fn=lambda o, a: np.array([-1.0, -1.0]))
    info = {"joint_pos": np.zeros((2, 1, 24)), "hand_actions": np.zeros((2, 1, 20))}
    r = hook(np.zeros(2), info, np.zeros((2, 5)), np.zeros((2, 3)), lambda o, a: np.array([-0.5, -3.0]))
    with torch.no_grad():
        r_hf = wrapper.buffer.model(torch.zeros(352)).item()  # type: ignore[attr-defined]
    np.testing.assert_allclose(r, [r_hf - 2.0 * 0.5, r_hf + 2.0 * 2.0], rtol=0, atol=1e-5)
    re_hook = PPORewardHook(make_reward_wrapper(FinetuneRewardConfig(variant="reward_engineering")))
    info = {"hand_torques": np.ones((2, 3)), "hand_qvel": np.zeros((2, 3))}
    np.testing.assert_allclose(
        re_hook(np.full(2, 2.0), info, np.zeros((2, 5)), np.zeros((2, 3)), lambda o, a: np.zeros(2)),
        np.full(2, 2.0 - 2.0 * 0.01 * 3),
        rtol=1e-6,
    )
