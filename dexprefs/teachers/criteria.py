"""Hidden "human-likeness" criteria of synthetic teachers (docs/teachers.md).

A criterion maps the arrays of one trajectory (what ``GET /api/v1/trajectories/{id}/arrays``
returns: ``joint_pos`` ``[H, n_hands, 24]`` scaled to [-1, 1] by the joint limits, ``actions``
``[H, n_hands, 20]`` in [-1, 1]) to a per-step reward ``r`` of shape ``[H]``: higher is more
human-like, averaged over the hands. A teacher turns ``r`` into one score per trajectory
(`dexprefs.teachers.noise.Teacher.score`).

The built-in criteria are *local in time*: ``r_t`` depends only on steps ``t-3 .. t`` (``jerk``)
or on step ``t`` alone (the others), so every ``r_t`` is a function of the reward model's 8-step
window ending at ``t`` (docs/reward_model.md) and an RM trained on an oracle's labels can learn it exactly.
Units are per control step (60 Hz), not per second.

Pluggable: `register_criterion` adds a function under a name; `resolve_criterion` also accepts
``"package.module:function"`` and imports it. A criterion takes a mapping of arrays and returns a
float array ``[H]``; `evaluate_criterion` checks that.

This module imports numpy only (no torch, no MuJoCo, no database).
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

Arrays = Mapping[str, NDArray]
Criterion = Callable[[Arrays], NDArray[np.float64]]

JOINT_DIM = 24
ACTION_DIM = 20

# Joint order of one hand in ``joint_pos`` (copied from ``sim.hands.HAND_JOINTS``, which imports
# MuJoCo; this package must not). WR = wrist, FF/MF/RF/LF = first/middle/ring/little finger,
# TH = thumb. For FF, MF, RF: J3 = abduction, J2 = knuckle (MCP) flexion, J1/J0 = middle and
# distal flexion. LF has J4 = metacarpal cup before them.
HAND_JOINTS: tuple[str, ...] = (
    "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1", "FFJ0",
    "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip

FLEXION_JOINTS: tuple[tuple[str, ...], ...] = (
    ("FFJ2", "FFJ1", "FFJ0"),
    ("MFJ2", "MFJ1", "MFJ0"),
    ("RFJ2", "RFJ1", "RFJ0"),
    ("LFJ2", "LFJ1", "LFJ0"),
)
"""The flexion joints of the four fingers, neighbours next to each other. Each has the range
0 .. 1.571 rad in the gymnasium-robotics Shadow Hand (``envs/assets/hand/robot.xml``), so a
scaled value s maps to (s + 1) / 2 * 1.571 rad; the thumb flexes about other axes and is left
out."""

FLEXION_INDEX = np.array([[HAND_JOINTS.index(j) for j in finger] for finger in FLEXION_JOINTS])

_lock = threading.Lock()
_registry: dict[str, Criterion] = {}


class CriterionError(ValueError):
    """An unknown criterion, one that cannot be imported, or one that returned a bad array."""


def _hands(arrays: Arrays, key: str, dim: int) -> NDArray[np.float64]:
    """``arrays[key]`` as float64 ``[H, n_hands, dim]`` (a single hand ``[H, dim]`` is accepted)."""
    if key not in arrays:
        raise CriterionError(f"the trajectory has no {key!r} array")
    value = np.asarray(arrays[key], dtype=np.float64)
    if value.ndim == 2:
        value = value[:, None, :]
    if value.ndim != 3 or value.shape[2] != dim or value.shape[0] < 1:
        raise CriterionError(f"{key} has shape {value.shape}, expected [H, n_hands, {dim}]")
    return value


def jerk(arrays: Arrays) -> NDArray[np.float64]:
    """``r_t = -mean_{hand, joint} (q_t - 3 q_{t-1} + 3 q_{t-2} - q_{t-3})^2``.

    The negative squared third finite difference of ``joint_pos`` (units: (scaled joint
    position / step^3)^2, where a scaled position of 1 is half a joint's range; multiply the
    difference by 60^3 for per second^3). Causal: ``r_t`` uses steps ``t-3 .. t``; the first three
    steps, which have no third difference of their own, repeat ``r_3``. Shorter than 4 steps: 0.
    Always <= 0; 0 for motion with constant velocity or acceleration.
    """
    q = _hands(arrays, "joint_pos", JOINT_DIM)
    horizon = q.shape[0]
    if horizon < 4:
        return np.zeros(horizon)
    d3 = np.diff(q, n=3, axis=0)  # d3[k] ends at step k + 3
    per_step = -np.mean(d3**2, axis=(1, 2))
    return np.concatenate([np.full(3, per_step[0]), per_step])


def joint_limit_margin(arrays: Arrays) -> NDArray[np.float64]:
    """``r_t = mean_{hand, joint} (1 - |q_t|)``: the mean distance of the joints to their nearer limit.

    Units: fraction of half a joint's range (``joint_pos`` is scaled so that the limits are -1 and
    +1). In [0, 1]: 1 when every joint sits at the middle of its range, 0 when every joint is at a
    limit. Depends on step ``t`` alone.
    """
    q = _hands(arrays, "joint_pos", JOINT_DIM)
    return np.mean(1.0 - np.abs(q), axis=(1, 2))


def finger_spread(arrays: Arrays) -> NDArray[np.float64]:
    """``r_t = -mean_{hand, (f, g) neighbours} (phi_f,t - phi_g,t)^2`` over FF-MF, MF-RF, RF-LF.

    ``phi_f`` is finger f's flexion as a fraction of its range: the mean of its three flexion
    joints (`FLEXION_JOINTS`) mapped from [-1, 1] to [0, 1] (0 straight, 1 fully curled). Human
    fingers flex together; a hand with one finger curled and its neighbour straight looks twisted.
    Units: (fraction of the flexion range)^2, in [-1, 0]. Depends on step ``t`` alone.
    """
    q = _hands(arrays, "joint_pos", JOINT_DIM)
    phi = (q[:, :, FLEXION_INDEX].mean(axis=3) + 1.0) / 2.0  # [H, n_hands, 4]
    return -np.mean(np.diff(phi, axis=2) ** 2, axis=(1, 2))


def action_magnitude(arrays: Arrays) -> NDArray[np.float64]:
    """``r_t = -mean_{hand, actuator} a_t^2``: the negative mean squared finger action.

    Units: (action)^2 with actions in [-1, 1], so in [-1, 0]. Depends on step ``t`` alone.
    """
    a = _hands(arrays, "actions", ACTION_DIM)
    return -np.mean(a**2, axis=(1, 2))


def action_rate(arrays: Arrays) -> NDArray[np.float64]:
    """``r_t = -mean_{hand, actuator} (a_t - a_{t-1})^2``: the negative mean squared change of the
    finger actions from one control step to the next.

    A hand whose commanded targets jump from step to step trembles, whatever its joints end up
    doing. Units: (action / step)^2 with actions in [-1, 1], so in [-4, 0]. Causal: ``r_t`` uses
    steps ``t-1 .. t``; step 0, which has no difference of its own, repeats ``r_1``. A single
    step: 0.
    """
    a = _hands(arrays, "actions", ACTION_DIM)
    horizon = a.shape[0]
    if horizon < 2:
        return np.zeros(horizon)
    per_step = -np.mean(np.diff(a, axis=0) ** 2, axis=(1, 2))
    return np.concatenate([per_step[:1], per_step])


BUILT_IN: dict[str, Criterion] = {
    "jerk": jerk,
    "joint_limit_margin": joint_limit_margin,
    "finger_spread": finger_spread,
    "action_magnitude": action_magnitude,
    "action_rate": action_rate,
}
_registry.update(BUILT_IN)


def register_criterion(name: str, fn: Criterion, *, replace: bool = False) -> None:
    """Make ``fn`` available to teachers as ``criterion=name``."""
    if not name or "," in name or "=" in name:
        raise CriterionError(f"criterion name {name!r}: must be non-empty without ',' or '='")
    if not callable(fn):
        raise CriterionError(f"criterion {name!r}: {fn!r} is not callable")
    with _lock:
        if name in _registry and not replace and _registry[name] is not fn:
            raise CriterionError(f"criterion {name!r} is already registered (pass replace=True)")
        _registry[name] = fn


def criteria() -> list[str]:
    """The names registered so far (built-in ones first)."""
    with _lock:
        return list(_registry)


def resolve_criterion(spec: str) -> Criterion:
    """A registered name, or ``"package.module:function"`` (imported and registered under ``spec``)."""
    with _lock:
        found = _registry.get(spec)
    if found is not None:
        return found
    if ":" not in spec:
        raise CriterionError(
            f"unknown criterion {spec!r}; built in: {', '.join(BUILT_IN)} (or give module:function)"
        )
    module_name, _, attribute = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise CriterionError(f"criterion {spec!r}: cannot import {module_name!r} ({exc})") from None
    fn = module
    for part in attribute.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            raise CriterionError(f"criterion {spec!r}: {module_name!r} has no {attribute!r}")
    if not callable(fn):
        raise CriterionError(f"criterion {spec!r}: {attribute!r} is not callable")
    register_criterion(spec, fn, replace=True)
    return fn


def evaluate_criterion(spec: str | Criterion, arrays: Arrays) -> NDArray[np.float64]:
    """Run a criterion on one trajectory and check its result: finite floats of shape ``[H]``."""
    fn = resolve_criterion(spec) if isinstance(spec, str) else spec
    horizon = _horizon(arrays)
    r = np.asarray(fn(arrays), dtype=np.float64)
    name = spec if isinstance(spec, str) else getattr(fn, "__name__", "criterion")
    if r.shape != (horizon,):
        raise CriterionError(f"criterion {name!r} returned shape {r.shape}, expected ({horizon},)")
    if not np.all(np.isfinite(r)):
        raise CriterionError(f"criterion {name!r} returned non-finite values")
    return r


def _horizon(arrays: Arrays) -> int:
    for key in ("joint_pos", "actions"):
        if key in arrays:
            return int(np.shape(arrays[key])[0])
    raise CriterionError("the trajectory has neither 'joint_pos' nor 'actions'")
