"""The task-agnostic reward model r_HF and the per-step reward for RL (docs/reward_model.md).

r_HF: one hand's window of M steps of [24 joint positions, 20 finger actions] (352 numbers for
M = 8, time-major, see :mod:`worker.training.rm.windows`) -> a score in [-1, 1]. MLP
352 -> 512 -> 512 -> 512 -> 128 -> 32 -> 1 with Tanh after every layer, the output included.

Per-step reward for RL: ``r_HF(tau_t) = 1/n_hands * sum_hand r_HF(window of hand ending at t)``,
the steps before 0 filled with the first frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from worker.training.rm.windows import ACTION_DIM, FRAME_DIM, JOINT_DIM, WINDOW, padded_step_windows


@dataclass(frozen=True)
class RewardModelConfig:
    """Shape of the reward model; saved with every artifact."""

    window: int = WINDOW
    """M, control steps per window."""
    frame_dim: int = FRAME_DIM
    """Numbers per hand per step: 24 joint positions then 20 finger actions."""
    hidden: tuple[int, ...] = (512, 512, 512, 128, 32)
    """Hidden layer widths; each Linear is followed by Tanh, the 1-unit output too."""

    @property
    def input_dim(self) -> int:
        return self.window * self.frame_dim

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["input_dim"] = self.input_dim
        d["input_layout"] = (
            f"window[m * {self.frame_dim} + f] = step m of {self.window} (oldest first); "
            f"f < {JOINT_DIM}: joint positions in [-1, 1], f >= {JOINT_DIM}: {ACTION_DIM} finger actions"
        )
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RewardModelConfig:
        return cls(window=int(d["window"]), frame_dim=int(d["frame_dim"]), hidden=tuple(d["hidden"]))


class RewardModel(nn.Module):
    """r_HF(window; phi) in [-1, 1]. ``forward(windows [..., M * 44]) -> [...]``."""

    def __init__(self, config: RewardModelConfig | None = None) -> None:
        super().__init__()
        self.config = config or RewardModelConfig()
        self.window = self.config.window
        self.input_dim = self.config.input_dim
        layers: list[nn.Module] = []
        d = self.input_dim
        for h in (*self.config.hidden, 1):
            layers += [nn.Linear(d, h), nn.Tanh()]
            d = h
        self.net = nn.Sequential(*layers)

    def forward(self, windows: Tensor) -> Tensor:
        if windows.shape[-1] != self.input_dim:
            raise ValueError(f"expected windows [..., {self.input_dim}], got {list(windows.shape)}")
        lead = windows.shape[:-1]
        return self.net(windows.reshape(-1, self.input_dim)).reshape(lead)

    def score_windows(self, windows: Tensor) -> Tensor:
        """Scores of windows [B, M * 44] -> [B] (with gradients; the training path)."""
        assert windows.ndim == 2, windows.shape
        return self(windows)


def _as_tensor(x: np.ndarray | Tensor, device: torch.device) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float32, device=device)


def _model_window(model: nn.Module) -> int:
    window = getattr(model, "window", WINDOW)
    return int(window)


@torch.no_grad()
def step_rewards(model: nn.Module, joint_pos: np.ndarray | Tensor, actions: np.ndarray | Tensor) -> Tensor:
    """Per-step r_HF of one trajectory: joint_pos [H, n_hands, 24], actions [H, n_hands, 20] -> [H].

    ``r[t] = mean_hand model(window of that hand ending at t)``, steps before 0 = first frame.
    Actions are clamped to [-1, 1] first (here and in :class:`StepRewardBuffer`).
    Works with an eager :class:`RewardModel`, an ensemble, or a loaded TorchScript module.
    """
    jp = np.asarray(joint_pos.cpu() if isinstance(joint_pos, Tensor) else joint_pos, dtype=np.float32)
    act = np.asarray(actions.cpu() if isinstance(actions, Tensor) else actions, dtype=np.float32)
    assert jp.ndim == 3 and jp.shape[2] == JOINT_DIM, jp.shape
    assert act.shape == (*jp.shape[:2], ACTION_DIM), (act.shape, jp.shape)
    act = np.clip(act, -1.0, 1.0)  # as the env applies them and trajectories store them
    windows = padded_step_windows(np.concatenate([jp, act], axis=-1), _model_window(model))
    device = next(iter(model.parameters())).device
    return model(_as_tensor(windows, device)).mean(dim=-1)


class StepRewardBuffer:
    """Per-step r_HF for N parallel envs: a buffer of the last M frames of each env.

    Call once per control step with that step's joint positions and hand actions, paired as
    stored trajectories pair them (the RM's training data); the reward is for the window
    ending at this step. ``done[i]`` true means
    env i's episode ended with this step: its next call starts a fresh window (first frame
    repeated), exactly as :func:`step_rewards` pads a trajectory.

    buffer: float32 [N, M, n_hands, 44], oldest step first.
    """

    def __init__(self, model: nn.Module, n_envs: int, n_hands: int, device: str | torch.device = "cpu"):
        self.model = model
        self.window = _model_window(model)
        self.n_envs = n_envs
        self.n_hands = n_hands
        self.device = torch.device(device)
        self.buffer = torch.zeros(n_envs, self.window, n_hands, FRAME_DIM, device=self.device)
        self.fresh = torch.ones(n_envs, dtype=torch.bool, device=self.device)

    def reset(self, env_mask: Tensor | np.ndarray | None = None) -> None:
        """Mark envs (bool [N]; all when None) so their next step starts a new window."""
        if env_mask is None:
            self.fresh[:] = True
        else:
            mask = torch.as_tensor(env_mask, dtype=torch.bool, device=self.device)
            assert mask.shape == (self.n_envs,), mask.shape
            self.fresh |= mask

    @torch.no_grad()
    def __call__(
        self,
        joint_pos: Tensor | np.ndarray,
        hand_actions: Tensor | np.ndarray,
        done: Tensor | np.ndarray | None = None,
    ) -> Tensor:
        """joint_pos [N, n_hands, 24], hand_actions [N, n_hands, 20], done [N] -> r_HF [N]."""
        jp = _as_tensor(joint_pos, self.device)
        act = _as_tensor(hand_actions, self.device).clamp(-1.0, 1.0)  # raw policy samples may exceed
        assert jp.shape == (self.n_envs, self.n_hands, JOINT_DIM), jp.shape
        assert act.shape == (self.n_envs, self.n_hands, ACTION_DIM), act.shape
        frame = torch.cat([jp, act], dim=-1)  # [N, n_hands, 44]
        self.buffer = torch.cat([self.buffer[:, 1:], frame[:, None]], dim=1)
        if bool(self.fresh.any()):
            self.buffer[self.fresh] = frame[self.fresh][:, None].expand(-1, self.window, -1, -1)
            self.fresh[:] = False
        windows = self.buffer.permute(0, 2, 1, 3).reshape(self.n_envs, self.n_hands, -1)
        r = self.model(windows).mean(dim=-1)
        assert r.shape == (self.n_envs,), r.shape
        if done is not None:
            self.reset(done)
        return r
