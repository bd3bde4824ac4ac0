"""PPO configuration: the paper's defaults (appendix "Hyperparameters", Bi-DexHands' PPO) in one dataclass.

Every field has a docstring; the config is saved as JSON beside every checkpoint, so each artifact
says how it was made. Per-task overrides from the paper's table live in `TASK_OVERRIDES`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

Variant = Literal["none", "entropy", "diversity"]
VARIANTS: tuple[str, ...] = ("none", "entropy", "diversity")


@dataclass
class PPOConfig:
    """Hyperparameters of one PPO run (one policy of a task's diverse set)."""

    # --- run ---
    task: str = "HandOver"
    """Task name passed to `sim.make`."""
    num_envs: int = 64
    """Parallel environments N (paper: 2048 on GPU; CPU runs use a few dozen)."""
    seed: int = 0
    """Seeds torch, numpy and the environments."""
    total_iterations: int = 200
    """PPO iterations (collect + update); the paper's "20000 episodes" are 20000 iterations."""
    device: str = "cpu"
    """Torch device of the networks and the rollout buffer ("cuda" on GPU workers)."""
    sim_backend: Literal["mujoco", "warp"] = "mujoco"
    """Physics of the training and evaluation envs (`sim.make`'s ``backend``): the C library in
    threads, or MuJoCo Warp on `sim_device`."""
    sim_device: str = "cuda"
    """The Warp device of ``sim_backend="warp"``: "cuda", "cuda:N", or "cpu" (for tests)."""

    # --- rollout and GAE ---
    rollout_steps: int = 8
    """Env steps per env per iteration (the table's "episode-length"); batch = N * rollout_steps."""
    gamma: float = 0.96
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    bootstrap_truncated: bool = False
    """Add gamma * V(final_obs) to the reward of time-out steps (needs `info["final_obs"]`).
    Off by default: Bi-DexHands treats time-outs as terminal."""

    success_bonus: float = 0.0
    """Added to the training reward at every step whose own success test holds
    (`info["step_success"]`, unlatched), so that holding the object inside the success radius
    pays where the task reward's distance term hardly changes. A shaping term of the optimiser:
    task rewards, returns and the reward models' inputs exclude it."""

    # --- update ---
    num_epochs: int = 5
    """Optimisation epochs over each batch."""
    num_minibatches: int = 4
    """Minibatches per epoch."""
    clip_range: float = 0.2
    """PPO ratio clip epsilon."""
    clip_value_loss: bool = True
    """Clip the value prediction around the old value by `clip_range` (Bi-DexHands does)."""
    value_loss_coef: float = 2.0
    """Weight of the value loss."""
    entropy_coef: float = 0.0
    """Entropy weight of the `none` and `diversity` variants (the table: 0, 0.02 for TwoCatchUnderarm)."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""
    normalize_advantages: bool = True
    """Standardise advantages over the whole batch before the epochs."""

    # --- optimiser and adaptive learning rate ---
    learning_rate: float = 3e-4
    """Initial Adam learning rate."""
    adaptive_lr: bool = True
    """Adapt lr per minibatch from the analytic Gaussian KL(old || new)."""
    desired_kl: float = 0.016
    """Target KL: KL > 2 * desired -> lr / 1.5; KL < desired / 2 -> lr * 1.5."""
    anneal_lr: bool = False
    """With a fixed lr (`adaptive_lr=False`): lr falls linearly from `learning_rate` at the first
    iteration to 0 after the last, so a fixed budget ends on small, settling steps."""
    init_optimizer: bool = False
    """A fresh run that starts from a checkpoint (a fine-tune, or an original from
    ``originals_from``) also takes that checkpoint's Adam moments, so that it continues the
    optimiser instead of taking a fresh Adam's first steps, which move every weight by about the
    lr whatever its gradient."""
    lr_min: float = 1e-5
    """Lower bound of the adaptive lr."""
    lr_max: float = 1e-2
    """Upper bound of the adaptive lr."""

    # --- networks ---
    actor_hidden: tuple[int, ...] = (1024, 1024, 512)
    """Actor MLP hidden sizes (ELU)."""
    critic_hidden: tuple[int, ...] = (1024, 1024, 512)
    """Critic MLP hidden sizes (ELU)."""
    init_noise_std: float = 0.8
    """Initial action std; the state-independent log-std starts at log(init_noise_std)."""
    final_noise_std: float | None = None
    """None: the log-std is a learned parameter. A value: the std is not learned but falls
    log-linearly from `init_noise_std` at the first iteration to this at the last
    (`losses.scheduled_log_std`), so that the mean action, which evaluation and trajectory
    collection use, ends as the policy PPO trained. A fine-tune from a checkpoint with a schedule
    restarts it at `init_noise_std` (unless `noise_std_from_start`)."""
    noise_std_from_start: bool = False
    """With a start checkpoint (`init_from`: a fine-tune's parent, a pretrained original): hold the
    action std at the start's own for the whole run (the std its last iteration used, its saved
    log-std), in place of `init_noise_std` and `final_noise_std`. A checkpoint collected in the
    middle of its schedule was trained at a larger std than the schedule's end: at lr 1e-4, one at
    std 0.32 fine-tuned at 0.1 fell from 0.73 to 0.13, held at 0.32 it kept 0.76
    (docs/experiments/2026-12-22-study-finetune-lr-1e-4-no-diversity). Refused without a start."""

    # --- observations ---
    obs_clip: float = 5.0
    """Observations (normalised ones when `normalize_obs`) are clipped to +-obs_clip."""
    normalize_obs: bool = False
    """Running mean/var observation normalisation (rl_games has it, Bi-DexHands does not)."""

    # --- diverse policy generation (eq. add_loss, Alg. 1) ---
    variant: Variant = "none"
    """`none`: plain PPO; `entropy`: entropy bonus zeta; `diversity`: xi * l_d(S) against finished ones."""
    zeta: float = 0.02
    """Entropy weight of the `entropy` variant (paper: 0.02)."""
    xi: float = 0.05
    """Weight of the diversity loss l_d(S) in the `diversity` variant (not given in the paper)."""
    diversity_delta: float = 1.0
    """Guard of l_d: log pi_i above -1 - delta is continued linearly (see `losses.diversity_loss`)."""

    # --- checkpoints and evaluation ---
    checkpoint_every: int = 50
    """Save a checkpoint every K iterations (paper: 1000) and at the last iteration."""
    eval_episodes: int = 10
    """Episodes per checkpoint evaluation (one per env); 0 skips evaluation."""
    eval_deterministic: bool = True
    """Evaluate with the mean action."""
    keep_success_threshold: float = 0.5
    """A checkpoint is kept for trajectory collection when its success rate is >= this."""

    def __post_init__(self) -> None:
        self.actor_hidden = tuple(int(h) for h in self.actor_hidden)
        self.critic_hidden = tuple(int(h) for h in self.critic_hidden)
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.anneal_lr and self.adaptive_lr:
            raise ValueError("anneal_lr needs adaptive_lr=False (the adaptive schedule sets lr itself)")
        if self.init_noise_std <= 0 or (self.final_noise_std is not None and self.final_noise_std <= 0):
            raise ValueError("init_noise_std and final_noise_std must be > 0")
        if self.success_bonus < 0:
            raise ValueError("success_bonus must be >= 0")
        if (self.num_envs * self.rollout_steps) % self.num_minibatches:
            raise ValueError("num_envs * rollout_steps must be divisible by num_minibatches")
        if self.lr_min > self.lr_max:
            raise ValueError(f"lr_min ({self.lr_min:g}) must be <= lr_max ({self.lr_max:g})")

    @property
    def batch_size(self) -> int:
        """Transitions per iteration."""
        return self.num_envs * self.rollout_steps

    @property
    def minibatch_size(self) -> int:
        """Transitions per minibatch."""
        return self.batch_size // self.num_minibatches

    @property
    def effective_entropy_coef(self) -> float:
        """The entropy weight actually used: zeta for the `entropy` variant, else `entropy_coef`."""
        return self.zeta if self.variant == "entropy" else self.entropy_coef

    @property
    def effective_xi(self) -> float:
        """The diversity weight actually used: xi for the `diversity` variant, else 0."""
        return self.xi if self.variant == "diversity" else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["actor_hidden"] = list(self.actor_hidden)
        d["critic_hidden"] = list(self.critic_hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PPOConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown PPOConfig fields: {sorted(unknown)}")
        return cls(**d)

    def save_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True))

    @classmethod
    def load_json(cls, path: str | Path) -> PPOConfig:
        return cls.from_dict(json.loads(Path(path).read_text()))


TASK_OVERRIDES: dict[str, dict[str, Any]] = {
    "LiftUnderarm": {"rollout_steps": 20, "num_epochs": 10},
    "BlockStack": {"num_minibatches": 8, "num_epochs": 2, "gamma": 0.9},
    "TwoCatchUnderarm": {"entropy_coef": 0.02},
}
"""The paper's per-task columns; every other task uses the defaults."""

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "cpu": {
        "actor_hidden": (256, 256, 128),
        "critic_hidden": (256, 256, 128),
        "normalize_obs": True,
        "adaptive_lr": False,
        "learning_rate": 3e-4,
        "num_epochs": 2,
    },
}
"""Named starting points under the task overrides. `paper`: the dataclass defaults (Bi-DexHands'
PPO, built for 2048 GPU envs). `cpu`: for 64 envs on 2 cores. Its fixed lr and 2 epochs won the
HandOver ablations of docs/ppo.md; the small nets and obs normalisation are carried over from the
first fixed-lr run and were not ablated."""


def iterations_for_env_steps(env_steps: int, num_envs: int, rollout_steps: int) -> int:
    """PPO iterations that cover at least `env_steps` transitions at `num_envs * rollout_steps` each."""
    if env_steps < 1:
        raise ValueError(f"env_steps must be >= 1, got {env_steps}")
    return -(-int(env_steps) // (num_envs * rollout_steps))


def config_for_task(
    task: str, preset: str = "paper", env_steps: int | None = None, **overrides: Any
) -> PPOConfig:
    """The preset, then the paper's overrides for `task`, then `overrides` (which win).

    `env_steps`, when given, sets `total_iterations` to the fewest iterations that cover it (it may
    not be combined with an explicit `total_iterations`).
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    values: dict[str, Any] = {"task": task, **PRESETS[preset], **TASK_OVERRIDES.get(task, {}), **overrides}
    if env_steps is not None:
        if "total_iterations" in overrides:
            raise ValueError("give env_steps or total_iterations, not both")
        probe = PPOConfig(**values)
        values["total_iterations"] = iterations_for_env_steps(env_steps, probe.num_envs, probe.rollout_steps)
    return PPOConfig(**values)
