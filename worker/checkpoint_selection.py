"""Which checkpoint of a policy an iteration collects, and its fine-tuned child starts from."""

from __future__ import annotations

from typing import Any

from server.db.models import Checkpoint


def select_checkpoint(checkpoints: list[Checkpoint]) -> tuple[Checkpoint, str | None]:
    """The checkpoint of one policy (``checkpoints`` oldest first) whose trajectories are collected
    and which its fine-tuned child starts from: the last one kept (evaluated at or above the keep
    threshold); if none was kept, the best evaluated one (the latest among equals), because a PPO
    run's last checkpoint can be far worse than its best (HandOver seed 2 went from eval success
    0.77 to 0.0 in its last third); if none was evaluated, the last. The note says which fallback."""
    kept = [c for c in checkpoints if c.kept]
    if kept:
        return kept[-1], None
    evaluated = [c for c in checkpoints if c.success_rate is not None]
    if evaluated:
        best = max(evaluated, key=lambda c: (c.success_rate, c.step))
        return best, (
            f"no checkpoint passed the keep threshold; fell back to its best evaluated one "
            f"(step {best.step}, success {best.success_rate}; last: step {checkpoints[-1].step}, "
            f"success {checkpoints[-1].success_rate})"
        )
    last = checkpoints[-1]
    return last, f"no checkpoint was evaluated; fell back to its last (step {last.step})"


def selected_checkpoint_ids(config: dict[str, Any]) -> list[int]:
    """The checkpoints an iteration's config selected for collection, one per policy."""
    return [int(v["checkpoint_id"]) for v in config.get("selected_checkpoints", {}).values()]
