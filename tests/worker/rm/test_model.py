import numpy as np
import pytest
import torch
from torch import nn

from worker.training.rm.model import RewardModel, StepRewardBuffer, step_rewards
from worker.training.rm.synthetic import smooth_trajectory
from worker.training.rm.windows import FRAME_DIM


def test_architecture_352_512_512_512_128_32_1_with_tanh_everywhere() -> None:
    model = RewardModel()
    linears = [m for m in model.net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (352, 512),
        (512, 512),
        (512, 512),
        (512, 128),
        (128, 32),
        (32, 1),
    ]
    kinds = [type(m) for m in model.net]
    assert kinds == [nn.Linear, nn.Tanh] * 6
    out = model(torch.randn(64, 352) * 1e3)
    assert out.shape == (64,) and out.abs().max() <= 1.0


def test_forward_keeps_leading_shape_and_rejects_wrong_width() -> None:
    model = RewardModel()
    x = torch.randn(3, 2, 352)
    torch.testing.assert_close(model(x), model(x.reshape(6, 352)).reshape(3, 2))
    torch.testing.assert_close(model.score_windows(x.reshape(6, 352)), model(x).reshape(6))
    with pytest.raises(ValueError, match="352"):
        model(torch.randn(4, 351))


def test_step_reward_padding_rule_and_mean_over_hands(rng: np.random.Generator) -> None:
    model = RewardModel().eval()
    traj = smooth_trajectory(rng, 12, n_hands=2, noise=0.1)
    r = step_rewards(model, traj.joint_pos, traj.actions)
    assert r.shape == (12,)
    frames = torch.from_numpy(traj.frames())  # [H, 2, 44]
    for t in (0, 3, 7, 11):
        steps = [max(0, t - 7 + m) for m in range(8)]  # first frame repeated for t < M - 1
        windows = frames[steps].permute(1, 0, 2).reshape(2, 8 * FRAME_DIM)
        with torch.no_grad():
            expected = model(windows).mean()
        assert r[t].item() == pytest.approx(expected.item(), abs=1e-6)
    # t = 0 sees the first frame 8 times
    with torch.no_grad():
        first = model(frames[0].repeat(1, 8)).mean()
    assert r[0].item() == pytest.approx(first.item(), abs=1e-6)


def test_buffer_matches_step_rewards_across_resets(rng: np.random.Generator) -> None:
    model = RewardModel().eval()
    # env 0 runs episodes of 5 then 9 steps, env 1 one episode of 14 steps
    e0a, e0b, e1 = (smooth_trajectory(rng, h, 2, 0.1) for h in (5, 9, 14))
    expected0 = torch.cat([step_rewards(model, e.joint_pos, e.actions) for e in (e0a, e0b)])
    expected1 = step_rewards(model, e1.joint_pos, e1.actions)
    jp0 = np.concatenate([e0a.joint_pos, e0b.joint_pos])
    act0 = np.concatenate([e0a.actions, e0b.actions])
    buf = StepRewardBuffer(model, n_envs=2, n_hands=2)
    got = []
    for t in range(14):
        done = torch.tensor([t == 4, False])
        jp = torch.from_numpy(np.stack([jp0[t], e1.joint_pos[t]]))
        act = torch.from_numpy(np.stack([act0[t], e1.actions[t]]))
        got.append(buf(jp, act, done))
    got_t = torch.stack(got)  # [14, 2]
    torch.testing.assert_close(got_t[:, 0], expected0, atol=1e-6, rtol=0)
    torch.testing.assert_close(got_t[:, 1], expected1, atol=1e-6, rtol=0)


def test_buffer_checks_shapes() -> None:
    buf = StepRewardBuffer(RewardModel(), n_envs=3, n_hands=1)
    with pytest.raises(AssertionError):
        buf(torch.zeros(3, 2, 24), torch.zeros(3, 2, 20))


def test_actions_are_clamped_like_the_env_applies_them() -> None:
    model = RewardModel().eval()
    jp = torch.full((2, 1, 24), 0.2)
    buf_raw, buf_clipped = StepRewardBuffer(model, 2, 1), StepRewardBuffer(model, 2, 1)
    raw = torch.tensor([3.0, -5.0])[:, None, None].expand(2, 1, 20)
    torch.testing.assert_close(buf_raw(jp, raw), buf_clipped(jp, raw.clamp(-1, 1)), rtol=0, atol=0)
    r = step_rewards(model, jp[:1].numpy(), raw[:1].numpy())
    torch.testing.assert_close(
        r, buf_clipped.model(torch.cat([jp[:1], raw[:1].clamp(-1, 1)], -1).repeat(1, 1, 8)).mean(-1).detach()
    )
