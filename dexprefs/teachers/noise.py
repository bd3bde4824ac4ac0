"""The B-Pref noise models (Lee et al. 2021, "B-Pref: Benchmarking Preference-Based RL") as one
`Teacher` dataclass: which criterion it scores with and how it turns two scores into an answer.

Score of a trajectory: ``s = sum_t w_t r_t`` with ``w_t = gamma^(H-1-t) / sum_k gamma^(H-1-k)``,
``r`` the criterion's per-step reward. With ``gamma = 1`` that is the plain mean over steps, so
trajectories of different lengths compare; ``gamma < 1`` is the *myopic* teacher, who remembers
mostly the end (``gamma = 0``: only the last step).

An answer, from the scores ``s_L`` and ``s_R`` of the trajectories shown on the left and right,
goes through these steps in B-Pref's order:

1. *skip* (``skip_threshold``): when ``max(s_L, s_R) < skip_threshold`` (both below it: nothing
   to learn) the teacher gives the lease back without a label and never asks for that pair again.
   Absolute, in the criterion's units.
2. *equal* (``threshold``): ``not_sure`` when ``|s_L - s_R| < threshold * (|s_L| + |s_R|) / 2``
   (``threshold_scale="relative"``, the default: 0.1 means "less than 10 % apart") or when
   ``|s_L - s_R| < threshold`` (``threshold_scale="absolute"``, in the criterion's units).
   B-Pref scales its threshold by the mean segment return of the run; a teacher here sees one pair
   at a time, so the relative form plays that part and is the same for every criterion.
3. *oracle* (``beta=None``, or inf): the higher score wins; an exact tie is ``not_sure``.
   *stochastic* (``beta`` finite): ``right`` with probability ``softmax(beta * [s_L, s_R])[1] =
   sigmoid(beta * (s_R - s_L))`` (``beta`` is in 1 / criterion units; ``beta = 0`` is a coin).
4. *mistake* (``eps``): a left/right answer is flipped with probability ``eps``.

Deviation from B-Pref: its skip and equal tests use the undiscounted return while the myopic
weights apply to the comparison only; here one score (with the myopic weights) serves all steps,
i.e. a myopic teacher also judges "equal" and "nothing to learn" from what it remembers.

Numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from dexprefs.teachers.criteria import Arrays, evaluate_criterion, resolve_criterion

Decision = Literal["left", "right", "not_sure", "skip"]
ThresholdScale = Literal["relative", "absolute"]
PROFILE_VERSION = 1


@dataclass(frozen=True)
class Teacher:
    """One synthetic teacher's hidden criterion and noise parameters (all B-Pref models at once;
    the defaults make an oracle)."""

    criterion: str = "jerk"
    """A registered criterion name or ``module:function`` (`dexprefs.teachers.criteria`)."""
    beta: float | None = None
    """Stochastic (Bradley-Terry) rationality; None or inf: oracle."""
    eps: float = 0.0
    """Mistake: probability of flipping a left/right answer."""
    threshold: float = 0.0
    """Equal: ``not_sure`` below this score gap (0: off); scaled per `threshold_scale`."""
    threshold_scale: ThresholdScale = "relative"
    gamma: float = 1.0
    """Myopic: step ``t`` of ``H`` weighs ``gamma^(H-1-t)``."""
    skip_threshold: float | None = None
    """Skip: release the pair when both scores are below this (None: never)."""
    seed: int = 0
    """Seeds `rng` (the stochastic and mistake draws)."""

    def __post_init__(self) -> None:
        beta = self.beta
        if beta is not None:
            beta = float(beta)
            if math.isinf(beta) and beta > 0:
                beta = None
            elif not (math.isfinite(beta) and beta >= 0):
                raise ValueError(f"beta must be >= 0 or inf, got {self.beta}")
        object.__setattr__(self, "beta", beta)
        if not (0.0 <= float(self.eps) <= 1.0):
            raise ValueError(f"eps must be in [0, 1], got {self.eps}")
        if not (math.isfinite(float(self.threshold)) and float(self.threshold) >= 0):
            raise ValueError(f"threshold must be >= 0, got {self.threshold}")
        if self.threshold_scale not in ("relative", "absolute"):
            raise ValueError(f"threshold_scale must be relative or absolute, got {self.threshold_scale!r}")
        if not (0.0 <= float(self.gamma) <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.skip_threshold is not None and not math.isfinite(float(self.skip_threshold)):
            raise ValueError(f"skip_threshold must be finite, got {self.skip_threshold}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed}")
        if not isinstance(self.criterion, str) or not self.criterion:
            raise ValueError("criterion must be a name or module:function")
        for name in ("eps", "threshold", "gamma"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.skip_threshold is not None:
            object.__setattr__(self, "skip_threshold", float(self.skip_threshold))
        object.__setattr__(self, "seed", int(self.seed))

    # ------------------------------------------------------------------ description
    @property
    def noise_models(self) -> tuple[str, ...]:
        """The B-Pref models this teacher combines, e.g. ``("stochastic", "equal")``; ``("oracle",)``
        when none."""
        active = (
            ("stochastic", self.beta is not None),
            ("mistake", self.eps > 0),
            ("equal", self.threshold > 0),
            ("myopic", self.gamma < 1),
            ("skip", self.skip_threshold is not None),
        )
        return tuple(name for name, on in active if on) or ("oracle",)

    def to_profile(self) -> dict[str, Any]:
        """Every parameter, JSON-ready: what goes into the account's ``profile["teacher"]``."""
        return {"version": PROFILE_VERSION, "noise": "+".join(self.noise_models), **asdict(self)}

    @classmethod
    def from_profile(cls, profile: Mapping[str, Any]) -> Teacher:
        """The inverse of `to_profile` (accepts the whole user profile or its ``teacher`` entry)."""
        data = profile.get("teacher", profile)
        if not isinstance(data, Mapping):
            raise ValueError("profile has no teacher parameters")
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def check(self) -> None:
        """Raise `CriterionError` when the criterion cannot be found or imported."""
        resolve_criterion(self.criterion)

    # ------------------------------------------------------------------ scoring
    def weights(self, horizon: int) -> NDArray[np.float64]:
        """The normalised myopic weights ``gamma^(H-1-t)`` of steps ``t = 0 .. H-1``."""
        w = np.power(self.gamma, np.arange(horizon - 1, -1, -1, dtype=np.float64))
        return w / w.sum()

    def score_rewards(self, r: NDArray[np.floating]) -> float:
        """The score of per-step rewards ``r`` ``[H]``."""
        r = np.asarray(r, dtype=np.float64)
        if r.ndim != 1 or r.size == 0:
            raise ValueError(f"per-step rewards must have shape [H] with H >= 1, got {r.shape}")
        return float(np.dot(self.weights(r.size), r))

    def score(self, arrays: Arrays) -> float:
        """The score of one trajectory's arrays under this teacher's criterion."""
        return self.score_rewards(evaluate_criterion(self.criterion, arrays))

    # ------------------------------------------------------------------ answering
    def is_equal(self, score_left: float, score_right: float) -> bool:
        if self.threshold <= 0:
            return False
        gap = abs(score_left - score_right)
        if self.threshold_scale == "absolute":
            return gap < self.threshold
        return gap < self.threshold * (abs(score_left) + abs(score_right)) / 2.0

    def decide(self, score_left: float, score_right: float, rng: np.random.Generator) -> Decision:
        """The answer for a pair shown with these scores on the left and on the right."""
        if self.skip_threshold is not None and max(score_left, score_right) < self.skip_threshold:
            return "skip"
        if self.is_equal(score_left, score_right):
            return "not_sure"
        choice: Decision
        if self.beta is None:
            if score_left == score_right:
                return "not_sure"
            choice = "right" if score_right > score_left else "left"
        else:
            choice = "right" if rng.random() < _sigmoid(self.beta * (score_right - score_left)) else "left"
        if self.eps > 0 and rng.random() < self.eps:
            choice = "left" if choice == "right" else "right"
        return choice

    def answer(self, left: Arrays, right: Arrays, rng: np.random.Generator) -> Decision:
        """Score both trajectories and decide (the left one is the one shown on the left)."""
        return self.decide(self.score(left), self.score(right), rng)


def _sigmoid(z: float) -> float:
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)
