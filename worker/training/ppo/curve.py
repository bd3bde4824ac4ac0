"""A standalone run's learning curve: `curve.csv` (one row per PPO iteration) and `curve.png`.

The CSV survives a kill: rows are appended and flushed as iterations finish, and a resumed run
first drops the rows after its checkpoint, so every row was produced by the weights that the next
row continued from. Evaluation columns are filled on checkpoint iterations only.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

CURVE_COLUMNS = (
    "iteration",
    "global_step",
    "wall_s",
    "env_steps_per_s",
    "episode_return",
    "episode_length",
    "success_rate",
    "eval_success_rate",
    "eval_return",
    "kl",
    "lr",
    "entropy",
    "action_std",
    "v_loss",
    "clip_fraction",
)
"""`success_rate` / `episode_return`: the last 100 finished training episodes (sampled actions);
`eval_*`: deterministic evaluation of the checkpoint saved at that iteration; `wall_s`: training
seconds since the run began, across resumes."""

BIDEXHANDS_PPO_RETURN: dict[str, tuple[tuple[float, float], ...]] = {
    "HandOver": ((10e6, 18.0), (20e6, 22.0), (50e6, 29.0), (100e6, 31.5)),
    "CatchUnderarm": ((10e6, 1.3), (20e6, 3.6), (50e6, 14.0), (100e6, 18.0)),
}
"""(env steps, mean test episode return) of Bi-DexHands' PPO over 10 seeds (PhysX, 2048 envs;
`dataset/<task>/ppo/test_rew_10seeds.csv` in PKU-MARL/DexterousHands). Same reward formulas as ours."""


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


class CurveWriter:
    """Appends one CSV row per iteration to `path`; `truncate_after(it)` on resume."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def rows(self) -> list[dict[str, str]]:
        if not self.path.exists():
            return []
        with self.path.open(newline="") as f:
            return list(csv.DictReader(f))

    def truncate_after(self, iteration: int) -> float:
        """Keep the rows up to `iteration`; return the last kept row's `wall_s` (0 when none)."""
        kept = [r for r in self.rows() if int(r["iteration"]) <= iteration]
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, CURVE_COLUMNS)
            writer.writeheader()
            writer.writerows(kept)
        return float(kept[-1]["wall_s"]) if kept else 0.0

    def append(self, row: Mapping[str, Any]) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        with self.path.open("a", newline="") as f:
            if new:
                f.write(",".join(CURVE_COLUMNS) + "\n")
            f.write(",".join(_cell(row.get(c)) for c in CURVE_COLUMNS) + "\n")


def _floats(rows: Sequence[Mapping[str, str]], x: str, y: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for r in rows:
        if r.get(y, "") not in ("", None) and r.get(x, "") not in ("", None):
            xs.append(float(r[x]))
            ys.append(float(r[y]))
    return xs, ys


def plot_curves(
    runs: Mapping[str, Sequence[Mapping[str, str]]],
    task: str,
    png_path: str | Path,
    title: str | None = None,
    reference: bool = True,
) -> Path:
    """Return and success against env steps for one or more runs (label -> curve.csv rows).

    Left: training episode return (solid) and deterministic eval return (dots), with Bi-DexHands'
    PPO test return for `task` as black squares when `BIDEXHANDS_PPO_RETURN` has it and `reference`
    is on. Right: training success (solid) and deterministic eval success (dots). The x axis is
    logarithmic when the Bi-DexHands points are drawn, so 1e5-1e8 steps share one axis.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, (ax_ret, ax_succ) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, rows) in enumerate(runs.items()):
        color = colors[k % len(colors)]
        ax_ret.plot(*_floats(rows, "global_step", "episode_return"), color=color, lw=1.2, label=label)
        ax_ret.plot(*_floats(rows, "global_step", "eval_return"), "o", color=color, ms=3)
        ax_succ.plot(*_floats(rows, "global_step", "success_rate"), color=color, lw=1.2, label=label)
        ax_succ.plot(*_floats(rows, "global_step", "eval_success_rate"), "o", color=color, ms=3)
    points = BIDEXHANDS_PPO_RETURN.get(task) if reference else None
    if points:
        ax_ret.plot(
            [s for s, _ in points],
            [r for _, r in points],
            "ks",
            ms=6,
            label="Bi-DexHands PPO (10 seeds)",
        )
        ax_ret.set_xscale("log")
        ax_succ.set_xscale("log")
        ax_succ.set_xlim(ax_ret.get_xlim())
    ax_ret.set_xlabel("env steps")
    ax_ret.set_ylabel("episode return (line: training, dots: eval)")
    ax_succ.set_xlabel("env steps")
    ax_succ.set_ylabel("success rate (line: training, dots: eval)")
    ax_succ.set_ylim(-0.02, 1.02)
    for ax in (ax_ret, ax_succ):
        ax.grid(alpha=0.3)
    ax_ret.legend(fontsize=8, loc="upper left")
    fig.suptitle(title or task)
    fig.tight_layout()
    png_path = Path(png_path)
    fig.savefig(png_path)
    plt.close(fig)
    return png_path
