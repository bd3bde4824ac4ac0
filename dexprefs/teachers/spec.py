"""The one-line teacher spec of ``dexprefs teach --teacher SPEC``.

``name=t1,criterion=jerk,noise=stochastic,beta=5,threshold=0.1,seed=0``: comma-separated
``key=value`` items, no spaces needed. ``name`` (the account's username) is required; everything
else has a default (an oracle on ``jerk`` with seed 0).

``noise`` names B-Pref presets, joined with ``+`` (``noise=stochastic+mistake``); each preset only
fills in defaults for parameters the spec does not give:

==========  ====================================================
oracle      nothing (the default)
stochastic  ``beta=1``
mistake     ``eps=0.1``
equal       ``threshold=0.1`` (relative: scores less than 10 % apart)
myopic      ``gamma=0.9``
skip        needs ``skip_threshold=`` (absolute, criterion units)
==========  ====================================================

Parameters: ``criterion`` (name or ``module:function``), ``beta`` (number, ``inf`` or ``none`` =
oracle), ``eps``, ``threshold``, ``threshold_scale`` (``relative`` | ``absolute``), ``gamma``,
``skip_threshold`` (number or ``none``), ``seed`` (integer). The account's stored profile records
the resulting parameters, not the presets.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from dexprefs.teachers.criteria import CriterionError
from dexprefs.teachers.noise import Teacher

USERNAME = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")  # server.schemas.users.USERNAME_PATTERN
PRESETS: dict[str, dict[str, Any]] = {
    "oracle": {},
    "stochastic": {"beta": 1.0},
    "mistake": {"eps": 0.1},
    "equal": {"threshold": 0.1},
    "myopic": {"gamma": 0.9},
    "skip": {},
}
FLOAT_KEYS = ("eps", "threshold", "gamma")
OPTIONAL_FLOAT_KEYS = ("beta", "skip_threshold")
KEYS = ("name", "criterion", "noise", *FLOAT_KEYS, *OPTIONAL_FLOAT_KEYS, "threshold_scale", "seed")


class SpecError(ValueError):
    """A teacher spec that cannot be used; the message is one readable line."""


@dataclass(frozen=True)
class TeacherSpec:
    name: str
    teacher: Teacher


def _number(key: str, text: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SpecError(f"teacher spec {spec!r}: {key}={text!r} is not a number") from None
    if math.isnan(value):
        raise SpecError(f"teacher spec {spec!r}: {key} must not be nan")
    return value


def parse_teacher_spec(spec: str) -> TeacherSpec:
    """Parse one spec; raises `SpecError` naming the problem. Checks that the criterion resolves."""
    items: dict[str, str] = {}
    for raw in spec.split(","):
        item = raw.strip()
        if not item:
            raise SpecError(f"teacher spec {spec!r}: empty item (stray comma?)")
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            raise SpecError(f"teacher spec {spec!r}: {item!r} is not key=value")
        if key not in KEYS:
            raise SpecError(f"teacher spec {spec!r}: unknown key {key!r} (known: {', '.join(KEYS)})")
        if key in items:
            raise SpecError(f"teacher spec {spec!r}: {key} given twice")
        items[key] = value

    name = items.pop("name", None)
    if name is None:
        raise SpecError(f"teacher spec {spec!r}: name= (the account's username) is required")
    if not USERNAME.match(name):
        raise SpecError(f"teacher spec {spec!r}: name {name!r} may use only letters, digits and _.@-")

    params: dict[str, Any] = {}
    presets = items.pop("noise", "oracle").split("+")
    for preset in presets:
        if preset not in PRESETS:
            raise SpecError(f"teacher spec {spec!r}: unknown noise {preset!r} (known: {', '.join(PRESETS)})")
        params.update(PRESETS[preset])
    if "criterion" in items:
        params["criterion"] = items.pop("criterion")
    if "threshold_scale" in items:
        params["threshold_scale"] = items.pop("threshold_scale")
    if "seed" in items:
        text = items.pop("seed")
        if not re.fullmatch(r"\d+", text):
            raise SpecError(f"teacher spec {spec!r}: seed={text!r} is not an integer >= 0")
        params["seed"] = int(text)
    for key, text in items.items():
        if key in OPTIONAL_FLOAT_KEYS and text.lower() == "none":
            params[key] = None
        else:
            params[key] = _number(key, text, spec)
    if "skip" in presets and params.get("skip_threshold") is None:
        raise SpecError(f"teacher spec {spec!r}: noise=skip needs skip_threshold= (in criterion units)")

    try:
        teacher = Teacher(**params)
        teacher.check()
    except CriterionError as exc:
        raise SpecError(f"teacher spec {spec!r}: {exc}") from None
    except ValueError as exc:
        raise SpecError(f"teacher spec {spec!r}: {exc}") from None
    return TeacherSpec(name, teacher)


def parse_teacher_specs(specs: list[str]) -> list[TeacherSpec]:
    """Several specs with distinct names."""
    parsed = [parse_teacher_spec(s) for s in specs]
    seen: set[str] = set()
    for item in parsed:
        if item.name in seen:
            raise SpecError(f"teacher name {item.name!r} is used by two --teacher specs")
        seen.add(item.name)
    return parsed
