"""The file given to ``dexprefs simulate --config`` and the error that stops a simulation."""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SimulationError(Exception):
    """The simulation cannot go on; the message is one readable line."""


ARM_NAME = re.compile(r"^[a-z0-9][a-z0-9-]{0,39}$")
ARM_KEYS = frozenset({"name", "finetune"})
"""An arm changes the fine-tuning reward only: its budget (``finetune_ppo``), tasks, collection and
evaluation are the main chain's, so that the comparison is at equal budget."""


@dataclass(frozen=True)
class Arm:
    """A baseline beside the main chain: from iteration 2 on, one iteration per main iteration that
    fine-tunes the arm's previous policies (the originals first) under ``finetune``, with the RM
    that fine-tunes the main iteration, and trains no RM and spends no train labels."""

    name: str
    finetune: dict[str, Any]


def _arms(path: Path, raw: object, iteration: dict[str, Any]) -> list[Arm]:
    from pydantic import ValidationError

    from server.schemas.iterations import IterationCreate

    if not isinstance(raw, list) or not all(isinstance(a, dict) for a in raw):
        raise SimulationError(f"{path}: 'arms' must be a list of objects with name and finetune")
    arms: list[Arm] = []
    for position, entry in enumerate(raw):
        where = f"{path}: arms[{position}]"
        unknown = sorted(set(entry) - ARM_KEYS)
        if unknown:
            raise SimulationError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: finetune, name")
        name = entry.get("name")
        if not isinstance(name, str) or not ARM_NAME.match(name):
            raise SimulationError(f"{where}.name: 1-40 lowercase letters, digits and '-', got {name!r}")
        if name in {arm.name for arm in arms}:
            raise SimulationError(f"{where}.name: {name!r} is already an arm")
        finetune = entry.get("finetune")
        if not isinstance(finetune, dict) or "variant" not in finetune:
            raise SimulationError(f"{where}.finetune: an object with at least the variant")
        body = iteration | {"finetune": finetune, "train_rm": False, "parent_id": 1}
        try:
            IterationCreate.model_validate(body)
        except ValidationError as exc:
            first = exc.errors()[0]
            raise SimulationError(f"{where}: {first['msg']}") from None
        arms.append(Arm(name=name, finetune=dict(finetune)))
    return arms


def _pretrained(path: Path, raw: object, iteration: dict[str, Any]) -> dict[str, Path]:
    from server.artifacts import missing_checkpoint_files

    if not isinstance(raw, dict) or not all(isinstance(v, str) for v in raw.values()):
        raise SimulationError(f"{path}: 'pretrained' maps a task to a checkpoint folder (a string)")
    folders: dict[str, Path] = {}
    for task, folder in raw.items():
        if task not in iteration.get("tasks", []):
            raise SimulationError(f"{path}: pretrained.{task}: not one of iteration.tasks")
        if "originals_from" in iteration:
            raise SimulationError(f"{path}: pretrained and iteration.originals_from exclude each other")
        resolved = (path.parent / folder).resolve()
        if (resolved / "checkpoints").is_dir():  # a `dexprefs train` run: its last complete checkpoint
            complete = sorted(
                c for c in (resolved / "checkpoints").glob("iter_*") if not missing_checkpoint_files(c)
            )
            if not complete:
                raise SimulationError(
                    f"{path}: pretrained.{task}: the run {resolved} has no complete checkpoint yet"
                )
            resolved = complete[-1]
        missing = missing_checkpoint_files(resolved)
        if missing:
            raise SimulationError(
                f"{path}: pretrained.{task}: {resolved} is neither a `dexprefs train` run nor a policy "
                f"checkpoint folder (no {', '.join(missing)})"
            )
        folders[task] = resolved
    return folders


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
    arms: list[Arm] = field(default_factory=list)
    """Baseline arms at equal budget (:class:`Arm`), run after each main iteration from 2 on."""
    pretrained: dict[str, Path] = field(default_factory=dict)
    """Per task, a policy checkpoint folder on this machine, or a ``dexprefs train`` run folder for
    its last checkpoint (relative to the config's folder), that the originals start from: the embedded run copies it into the artifact store and names the
    copy in the iteration's ``originals_from``."""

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
        known = {
            "iteration",
            "teachers",
            "iterations",
            "evaluate",
            "iteration_timeout_s",
            "arms",
            "pretrained",
        }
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
            arms=_arms(path, data.get("arms", []), data["iteration"]),
            pretrained=_pretrained(path, data.get("pretrained", {}), data["iteration"]),
        )
