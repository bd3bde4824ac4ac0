"""The file given to ``dexprefs simulate --config`` and the error that stops a simulation."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SimulationError(Exception):
    """The simulation cannot go on; the message is one readable line."""


@dataclass
class SimulationConfig:
    """The file given to ``dexprefs simulate --config``: JSON or TOML."""

    iteration: dict[str, Any]
    """The body of ``POST /api/v1/iterations`` used for every iteration (parent set by simulate)."""
    teachers: list[str]
    """Teacher specs, as for ``dexprefs teach --teacher``."""
    iterations: int = 2
    evaluate: dict[str, Any] = field(default_factory=dict)
    """The body of ``POST /api/v1/iterations/{id}/evaluate``."""
    iteration_timeout_s: float = 3600.0

    @classmethod
    def load(cls, path: Path) -> SimulationConfig:
        try:
            text = path.read_text()
        except OSError as exc:
            raise SimulationError(f"cannot read {path}: {exc.strerror}") from None
        try:
            data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SimulationError(
                f"{path} is not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: {exc}"
            ) from None
        known = {"iteration", "teachers", "iterations", "evaluate", "iteration_timeout_s"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SimulationError(
                f"{path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}"
            )
        if not isinstance(data.get("iteration"), dict):
            raise SimulationError(f"{path}: 'iteration' (the POST /api/v1/iterations body) is required")
        teachers = data.get("teachers", [])
        if not isinstance(teachers, list) or not all(isinstance(t, str) for t in teachers):
            raise SimulationError(f"{path}: 'teachers' must be a list of teacher specs (strings)")
        return cls(
            iteration=data["iteration"],
            teachers=teachers,
            iterations=int(data.get("iterations", 2)),
            evaluate=dict(data.get("evaluate", {})),
            iteration_timeout_s=float(data.get("iteration_timeout_s", 3600.0)),
        )
