"""Reward wrappers for fine-tuning a task policy (docs/reward_model.md), called by the PPO trainer per step.

One interface: ``wrapper(RewardInputs) -> r [N]`` and ``wrapper.stats()``; pick the variant
with :class:`FinetuneRewardConfig.variant` and build it with :func:`make_reward_wrapper`.

- ``task``: ``r = r_task`` (the original policy's reward).
- ``rm`` (seed eq. ``rm_obj1``): ``r = r_task + alpha * c * r_HF(tau_t)``.
- ``kl_ablation`` (seed eq. ``rm_obj2``): ``r = r_HF(tau_t) - beta * (log pi_theta(a_t|s_t) -
  log pi_theta0(a_t|s_t))``, pi_theta0 the starting checkpoint; r_task is tracked in c only.
- ``reward_engineering`` (appendix "Comparison with Reward Engineering"):
  ``r = r_task - s * (c5 * ||tau||^2 + c6 * tau . qdot)`` over the hand joints, s the
  task-reward scale (c, or a fixed value).

c = |running mean of r_task|: an exponential moving average of the per-call mean of r_task
over all envs, bias-corrected like Adam's moments so the first calls are not pulled to 0;
it is updated with the current r_task before it is used. Every variant tracks it.

Call once per control step with that step's joint positions and hand actions (paired as in
stored trajectories) and ``done`` from that step; r_HF comes from a :class:`StepRewardBuffer` (window
ending at t, first frame repeated after a reset, mean over hands).

This module takes arrays only; it imports neither the PPO code nor sim.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal, TypeVar

import numpy as np
import torch
from torch import Tensor, nn

from worker.training.rm.model import StepRewardBuffer

RewardVariant = Literal["task", "rm", "kl_ablation", "reward_engineering"]
ArrayT = TypeVar("ArrayT", Tensor, np.ndarray)


def actuator_effort(tau: ArrayT, qdot: ArrayT, c5: float, c6: float) -> ArrayT:
    """The reward-engineering penalty before its scale: ``c5 * ||tau||^2 + c6 * tau . qdot``.

    tau, qdot ``[..., n_dof]`` (hand-joint actuator forces and joint velocities) -> ``[...]``;
    numpy or torch alike, so evaluations measure exactly what the baseline penalises.
    """
    return c5 * (tau * tau).sum(-1) + c6 * (tau * qdot).sum(-1)


@dataclass
class FinetuneRewardConfig:
    """Which fine-tuning reward and its coefficients; saved with the fine-tuned policy."""

    variant: RewardVariant = "rm"
    """``task``, ``rm`` (eq. rm_obj1), ``kl_ablation`` (eq. rm_obj2) or ``reward_engineering``."""
    alpha: float = 0.2
    """Weight of r_HF relative to the task-reward magnitude c (eq. rm_obj1)."""
    adaptive_c: bool = True
    """Scale r_HF by c = |running mean of r_task|; False uses c = 1 (the paper's scaling ablation)."""
    c_decay: float = 0.99
    """Per-call decay of the moving average behind c (about 1 / (1 - decay) calls of memory)."""
    beta: float = 20.0
    """KL weight of the ablation objective (eq. rm_obj2)."""
    c5: float = 0.01
    """Torque penalty coefficient (times the task-reward scale)."""
    c6: float = 0.02
    """Energy (tau . qdot) penalty coefficient (times the task-reward scale)."""
    task_reward_scale: float | None = None
    """Scale of c5 and c6; None uses the running magnitude c of the task reward."""

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class RewardInputs:
    """What the PPO trainer hands a wrapper per control step, for N envs.

    Only ``r_task`` is always needed; each variant names the others it reads.
    """

    r_task: Tensor
    """[N] task reward of this step."""
    joint_pos: Tensor | None = None
    """[N, n_hands, 24] hand joint positions of this step, scaled to [-1, 1] (rm, kl_ablation)."""
    hand_actions: Tensor | None = None
    """[N, n_hands, 20] finger actions of this step, in [-1, 1] (rm, kl_ablation)."""
    done: Tensor | None = None
    """[N] bool, the episode ended with this step; the next step starts a new RM window."""
    log_prob: Tensor | None = None
    """[N] log pi_theta(a_t | s_t) of the action taken, joint over action dims (kl_ablation)."""
    ref_log_prob: Tensor | None = None
    """[N] log pi_theta0(a_t | s_t) under the starting checkpoint (kl_ablation)."""
    torques: Tensor | None = None
    """[N, n_dof] actuator torques of the hand joints (reward_engineering)."""
    qvel: Tensor | None = None
    """[N, n_dof] velocities of the same hand joints (reward_engineering)."""


class RunningMagnitude:
    """c = |m_hat|, m_hat the bias-corrected EMA of the per-call mean of r_task.

    ``m_k = decay * m_{k-1} + (1 - decay) * mean(r_task_k)``, ``m_hat_k = m_k / (1 - decay^k)``.
    """

    def __init__(self, decay: float = 0.99) -> None:
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must be in [0, 1), got {decay}")
        self.decay = decay
        self.mean_ema = 0.0
        self.count = 0

    def update(self, r_task: Tensor) -> None:
        self.count += 1
        self.mean_ema = self.decay * self.mean_ema + (1.0 - self.decay) * float(r_task.mean())

    @property
    def mean(self) -> float:
        """Bias-corrected running mean of r_task (0 before the first update)."""
        return self.mean_ema / (1.0 - self.decay**self.count) if self.count else 0.0

    @property
    def value(self) -> float:
        return abs(self.mean)

    def state_dict(self) -> dict[str, float]:
        return {"mean_ema": self.mean_ema, "count": self.count, "decay": self.decay}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.mean_ema, self.count, self.decay = float(state["mean_ema"]), int(state["count"]), state["decay"]


def _need(x: Tensor | None, name: str, variant: str) -> Tensor:
    if x is None:
        raise ValueError(f"reward variant {variant!r} needs RewardInputs.{name}")
    return x


class RewardWrapper:
    """Base: tracks c on every call; subclasses define :meth:`shape`."""

    variant: RewardVariant = "task"

    def __init__(self, config: FinetuneRewardConfig) -> None:
        self.config = config
        self.c_tracker = RunningMagnitude(config.c_decay)
        self._last: dict[str, float] = {}

    @property
    def c(self) -> float:
        """|running mean of r_task| (1.0 when ``adaptive_c`` is off)."""
        return self.c_tracker.value if self.config.adaptive_c else 1.0

    def __call__(self, inputs: RewardInputs) -> Tensor:
        r_task = inputs.r_task
        assert r_task.ndim == 1, f"r_task must be [N], got {list(r_task.shape)}"
        self.c_tracker.update(r_task)
        r = self.shape(inputs)
        assert r.shape == r_task.shape, (r.shape, r_task.shape)
        self._last.update(
            {"c": self.c, "r_task_running_mean": self.c_tracker.mean, "r_task": float(r_task.mean())}
        )
        self._last["reward"] = float(r.mean())
        return r

    def shape(self, inputs: RewardInputs) -> Tensor:
        return inputs.r_task

    def stats(self) -> dict[str, float]:
        """Means over envs of the last call's terms, and c: for learning curves."""
        return dict(self._last)

    def reset(self, done: Tensor | np.ndarray) -> None:
        """Envs with ``done`` [N] true start a new RM window at their next step (RM variants)."""

    def state_dict(self) -> dict[str, float]:
        """The running task-reward mean, to save with a PPO checkpoint."""
        return self.c_tracker.state_dict()

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.c_tracker.load_state_dict(state)


class _RMRewardBase(RewardWrapper):
    """Shared by ``rm`` and ``kl_ablation``: r_HF per env from a step buffer of RM windows."""

    def __init__(self, config: FinetuneRewardConfig, buffer: StepRewardBuffer) -> None:
        super().__init__(config)
        self.buffer = buffer

    def reset(self, done: Tensor | np.ndarray) -> None:
        self.buffer.reset(done)

    def r_hf(self, inputs: RewardInputs) -> Tensor:
        jp = _need(inputs.joint_pos, "joint_pos", self.variant)
        act = _need(inputs.hand_actions, "hand_actions", self.variant)
        return self.buffer(jp, act, inputs.done).to(inputs.r_task.device)


class RMReward(_RMRewardBase):
    """Seed eq. ``rm_obj1``: ``r = r_task + alpha * c * r_HF(tau_t)``, all [N]."""

    variant: RewardVariant = "rm"

    def shape(self, inputs: RewardInputs) -> Tensor:
        r_hf = self.r_hf(inputs)
        self._last["r_hf"] = float(r_hf.mean())
        return inputs.r_task + self.config.alpha * self.c * r_hf


class KLAblationReward(_RMRewardBase):
    """Seed eq. ``rm_obj2``: ``r = r_HF(tau_t) - beta * (log pi_theta - log pi_theta0)``, all [N]."""

    variant: RewardVariant = "kl_ablation"

    def shape(self, inputs: RewardInputs) -> Tensor:
        r_hf = self.r_hf(inputs)
        log_ratio = _need(inputs.log_prob, "log_prob", self.variant) - _need(
            inputs.ref_log_prob, "ref_log_prob", self.variant
        )
        assert log_ratio.shape == r_hf.shape, (log_ratio.shape, r_hf.shape)
        self._last.update({"r_hf": float(r_hf.mean()), "log_ratio": float(log_ratio.mean())})
        return r_hf - self.config.beta * log_ratio.detach()


class RewardEngineering(RewardWrapper):
    """``r = r_task - s * (c5 * ||tau||^2 + c6 * tau . qdot)``; tau, qdot [N, n_dof] -> [N]."""

    variant: RewardVariant = "reward_engineering"

    @property
    def scale(self) -> float:
        s = self.config.task_reward_scale
        return self.c_tracker.value if s is None else s

    def shape(self, inputs: RewardInputs) -> Tensor:
        tau = _need(inputs.torques, "torques", self.variant)
        qdot = _need(inputs.qvel, "qvel", self.variant)
        assert tau.ndim == 2 and tau.shape == qdot.shape, (tau.shape, qdot.shape)
        assert tau.shape[0] == inputs.r_task.shape[0], (tau.shape, inputs.r_task.shape)
        cfg = self.config
        penalty = self.scale * actuator_effort(tau, qdot, cfg.c5, cfg.c6)
        self._last.update({"penalty": float(penalty.mean()), "scale": self.scale})
        return inputs.r_task - penalty


def make_reward_wrapper(
    config: FinetuneRewardConfig,
    reward_model: nn.Module | None = None,
    n_envs: int | None = None,
    n_hands: int | None = None,
    device: str | torch.device = "cpu",
) -> RewardWrapper:
    """The wrapper for ``config.variant``; ``rm`` and ``kl_ablation`` need the RM and env shape."""
    if config.variant == "task":
        return RewardWrapper(config)
    if config.variant == "reward_engineering":
        return RewardEngineering(config)
    if config.variant in ("rm", "kl_ablation"):
        if reward_model is None or n_envs is None or n_hands is None:
            raise ValueError(f"variant {config.variant!r} needs reward_model, n_envs and n_hands")
        buffer = StepRewardBuffer(reward_model, n_envs, n_hands, device)
        return RMReward(config, buffer) if config.variant == "rm" else KLAblationReward(config, buffer)
    raise ValueError(f"unknown reward variant {config.variant!r}")


LogProbFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(obs [N, obs_dim], actions [N, act_dim]) -> log pi(a|s) [N], joint over action dims."""


class PPORewardHook:
    """A wrapper in the PPO trainer's ``reward_transform`` shape (duck-typed, PPO not imported).

    ``hook(task_reward [N], info, obs [N, obs_dim], actions [N, act_dim], log_prob_fn) -> [N]``
    and ``hook.reset(done [N])``, called by the trainer after each step. Reads
    ``info["joint_pos"]`` [N, n_hands, 24] and ``info["hand_actions"]`` [N, n_hands, 20] (RM
    variants), ``log_prob_fn`` and ``ref_log_prob_fn`` (the starting checkpoint's, kl_ablation),
    ``info[torques_key]`` and ``info[qvel_key]`` [N, n_dof] (reward_engineering).

    The (joint_pos, action) pairing per step must be the one stored in trajectories, the RM's
    training data.
    """

    def __init__(
        self,
        wrapper: RewardWrapper,
        ref_log_prob_fn: LogProbFn | None = None,
        torques_key: str = "hand_torques",
        qvel_key: str = "hand_qvel",
    ) -> None:
        if wrapper.variant == "kl_ablation" and ref_log_prob_fn is None:
            raise ValueError("kl_ablation needs ref_log_prob_fn, the starting checkpoint's log-probability")
        self.wrapper = wrapper
        self.ref_log_prob_fn = ref_log_prob_fn
        self.torques_key = torques_key
        self.qvel_key = qvel_key

    def __call__(
        self,
        task_reward: np.ndarray,
        info: Mapping[str, Any],
        obs: np.ndarray,
        actions: np.ndarray,
        log_prob_fn: LogProbFn,
    ) -> np.ndarray:
        def t(x: Any) -> Tensor:
            return torch.as_tensor(np.asarray(x), dtype=torch.float32)

        inputs = RewardInputs(r_task=t(task_reward))
        variant = self.wrapper.variant
        if variant in ("rm", "kl_ablation"):
            inputs.joint_pos, inputs.hand_actions = t(info["joint_pos"]), t(info["hand_actions"])
        if variant == "kl_ablation":
            assert self.ref_log_prob_fn is not None
            inputs.log_prob = t(log_prob_fn(obs, actions))
            inputs.ref_log_prob = t(self.ref_log_prob_fn(obs, actions))
        if variant == "reward_engineering":
            inputs.torques, inputs.qvel = t(info[self.torques_key]), t(info[self.qvel_key])
        return self.wrapper(inputs).cpu().numpy()

    def reset(self, done: np.ndarray) -> None:
        self.wrapper.reset(done)

    def stats(self) -> dict[str, float]:
        return self.wrapper.stats()
