"""The recorded checkpoint evaluations of a study's policies, read from its artifact store: a plot
and one line per policy (docs/results.md).

    .venv/bin/python scripts/study_originals.py ARTIFACTS_DIR OUT.png
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def evaluations(policy_dir: Path) -> list[tuple[int, float]]:
    """(env steps, recorded deterministic success) of each evaluated checkpoint, oldest first."""
    rows = []
    for checkpoint in sorted((policy_dir / "checkpoints").glob("iter_*")):
        if (checkpoint / "eval.json").is_file() and (checkpoint / "state.json").is_file():
            state = json.loads((checkpoint / "state.json").read_text())
            rows.append(
                (
                    int(state["global_step"]),
                    json.loads((checkpoint / "eval.json").read_text())["success_rate"],
                )
            )
    return rows


def main() -> None:
    artifacts, out = Path(sys.argv[1]), Path(sys.argv[2])
    fig, ax = plt.subplots(figsize=(8, 4))
    for policy_dir in sorted((artifacts / "policies").iterdir(), key=lambda p: int(p.name)):
        rows = evaluations(policy_dir)
        if not rows:
            continue
        steps, success = zip(*rows, strict=True)
        ax.plot([s / 1e6 for s in steps], success, marker=".", label=f"policy {policy_dir.name}")
        best = max(rows, key=lambda r: (r[1], r[0]))
        print(
            f"policy {policy_dir.name}: {len(rows)} evaluations to {steps[-1] / 1e6:.2f}M, "
            f"best {best[1]:.2f} at {best[0] / 1e6:.2f}M, last {success[-1]:.2f}"
        )
    ax.axhline(0.8, color="grey", linestyle="--", linewidth=1, label="keep threshold")
    ax.set_xlabel("env steps (M)")
    ax.set_ylabel("recorded deterministic success (64 episodes)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Study originals (HandOver), checkpoint evaluations")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
