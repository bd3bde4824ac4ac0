"""Dashboard plots: data in, PNG bytes out (docs/iterations.md).

Pure functions over plain data, no database. matplotlib is imported inside the functions, so the
API starts without it, and figures are built with ``matplotlib.figure.Figure`` on the Agg canvas,
never through ``pyplot``: its global state is not thread-safe, and FastAPI renders sync routes in
a thread pool. A function with nothing to draw raises ``NoData`` with a sentence saying why.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

PLOTS_VERSION = "1"
"""Part of every plot's ETag: bump it when a plot's look changes, so browsers fetch it again."""

KIND_COLOURS = {
    "original": "#1f5fbf",
    "rm_finetuned": "#e0701a",
    "re_baseline": "#2b9348",
    "kl_ablation": "#b5179e",
    "external": "#6c757d",
    "task_finetuned": "#8d6e63",
}
KIND_MARKERS = {
    "original": "o",
    "rm_finetuned": "s",
    "re_baseline": "^",
    "kl_ablation": "D",
    "external": "X",
    "task_finetuned": "v",
}
KIND_NAMES = {
    "original": "original",
    "rm_finetuned": "Policy+RM (fine-tuned)",
    "re_baseline": "RE baseline",
    "kl_ablation": "KL ablation",
    "external": "external",
    "task_finetuned": "task-only fine-tuning",
}
CURVE_ROWS: tuple[tuple[str, str], ...] = (
    ("task_reward", "task reward"),
    ("success_rate", "success rate"),
    ("r_hf", "r_HF"),
)
"""(metrics key, axis label): the learning-curve rows, top to bottom."""


class NoData(ValueError):
    """Nothing to draw; the message says what is missing."""


@dataclass(frozen=True)
class Curve:
    """One policy's training metrics, one value per PPO iteration (``None`` where it has none)."""

    policy_id: int
    task: str
    kind: str
    steps: Sequence[int]
    values: Mapping[str, Sequence[float | None]] = field(default_factory=dict)
    """Metric key -> values aligned with ``steps``."""
    offset: int = 0
    """Added to ``steps``: a fine-tuning run starts where its parent's curve ends."""
    earlier: bool = False
    """A parent policy trained in an earlier iteration, drawn dashed and faint for context."""


@dataclass(frozen=True)
class ConsistencyPoint:
    policy_id: int
    task: str
    kind: str
    c_hf: float | None
    rm_score: float | None


def finite(value: Any) -> float | None:
    """``value`` as a float, or None when it is missing, not a number, NaN or infinite."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _figure(width: float, height: float, dpi: int = 100):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", facecolor="white")
    return buffer.getvalue()


def pearson(xs: Sequence[float], ys: Sequence[float]) -> float | None:
    """Pearson's r; ``None`` with fewer than 3 points or when either side is constant."""
    if len(xs) != len(ys):
        raise ValueError("one y per x")
    n = len(xs)
    if n < 3:
        return None
    mx, my = sum(xs) / n, sum(ys) / n
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    if sxx <= 0 or syy <= 0:
        return None
    return sxy / math.sqrt(sxx * syy)


def learning_curves_png(
    curves: Sequence[Curve], tasks: Sequence[str] | None = None, rows: Sequence[tuple[str, str]] = CURVE_ROWS
) -> bytes:
    """One column per task, one row per metric (task reward, success rate, r_HF), one line per
    policy coloured by kind; x is the PPO iteration, and a fine-tuning run continues after its
    parent's curve (its ``offset``), with a dotted line where fine-tuning starts."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    curves = [c for c in curves if len(c.steps)]
    if not curves:
        raise NoData("no training metrics yet: the PPO jobs have not reported an iteration")
    tasks = list(tasks) if tasks else list(dict.fromkeys(c.task for c in curves))
    figure = _figure(max(4.4 * len(tasks), 8.0), 2.2 * len(rows) + 0.9)
    axes = figure.subplots(len(rows), len(tasks), squeeze=False, sharex="col")
    kinds_drawn: dict[str, None] = {}
    any_earlier = any_offset = False
    for col, task in enumerate(tasks):
        mine = [c for c in curves if c.task == task]
        column_drawn = False
        axes[0][col].set_title(task, fontsize=11, fontweight="bold")
        for row, (key, label) in enumerate(rows):
            ax = axes[row][col]
            drawn = False
            for curve in mine:
                series = curve.values.get(key, ())
                xs, ys = [], []
                for step, value in zip(curve.steps, series, strict=False):
                    xs.append(step + curve.offset)
                    number = finite(value)
                    ys.append(math.nan if number is None else number)
                if not any(not math.isnan(y) for y in ys):
                    continue
                colour = KIND_COLOURS.get(curve.kind, "#333333")
                ax.plot(
                    xs,
                    ys,
                    color=colour,
                    linewidth=1.0 if curve.earlier else 1.6,
                    linestyle="--" if curve.earlier else "-",
                    alpha=0.55 if curve.earlier else 0.95,
                    marker="." if len(xs) <= 12 else None,
                )
                drawn = True
                kinds_drawn.setdefault(curve.kind)
                any_earlier |= curve.earlier
                if curve.offset and not curve.earlier:
                    ax.axvline(curve.offset, color="#888888", linewidth=0.8, linestyle=":")
                    any_offset = True
            column_drawn |= drawn
            if not drawn:
                ax.set_yticks([])
                why = "not an RM fine-tuning run" if key == "r_hf" else "no values yet"
                ax.text(
                    0.5,
                    0.5,
                    f"no {label}: {why}",
                    ha="center",
                    va="center",
                    transform=ax.transAxes,
                    color="#6c757d",
                    fontsize=9,
                )
            if key == "success_rate":
                ax.set_ylim(-0.05, 1.05)
            if col == 0:
                ax.set_ylabel(label)
            if row == len(rows) - 1:
                ax.set_xlabel("PPO iteration")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
        if not column_drawn:
            axes[-1][col].set_xticks([])  # shared by the column: no ticks for a task without metrics
    handles = [
        Line2D(
            [], [], color=KIND_COLOURS.get(kind, "#333333"), linewidth=1.8, label=KIND_NAMES.get(kind, kind)
        )
        for kind in sorted(
            kinds_drawn, key=lambda k: list(KIND_COLOURS).index(k) if k in KIND_COLOURS else 99
        )
    ]
    if any_earlier:
        handles.append(Line2D([], [], color="#555555", linestyle="--", label="parent (earlier iteration)"))
    if any_offset:
        handles.append(Line2D([], [], color="#888888", linestyle=":", label="fine-tuning starts"))
    figure.legend(handles=handles, loc="outside lower center", ncols=max(len(handles), 1), fontsize=9)
    return _png(figure)


def consistency_png(points: Sequence[ConsistencyPoint]) -> bytes:
    """c_HF against the RM score, one point per policy: colour by task, marker by kind, Pearson's
    r over the points in the title."""
    from matplotlib.lines import Line2D

    usable = [
        (p, x, y)
        for p in points
        if (x := finite(p.rm_score)) is not None and (y := finite(p.c_hf)) is not None
    ]
    if not usable:
        raise NoData("no consistency points yet: the evaluation has not been analysed")
    tasks = list(dict.fromkeys(p.task for p, _, _ in usable))
    kinds = list(dict.fromkeys(p.kind for p, _, _ in usable))
    palette = [
        "#1f77b4",
        "#d62728",
        "#2ca02c",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
        "#ff7f0e",
    ]
    colour = {task: palette[i % len(palette)] for i, task in enumerate(tasks)}
    figure = _figure(7.6, 4.6)
    ax = figure.subplots()
    for p, x, y in usable:
        ax.scatter(
            x,
            y,
            s=60,
            color=colour[p.task],
            marker=KIND_MARKERS.get(p.kind, "o"),
            edgecolors="black",
            linewidths=0.5,
            zorder=3,
        )
        ax.annotate(str(p.policy_id), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7)
    xs = [x for _, x, _ in usable]
    ys = [y for _, _, y in usable]
    r = pearson(xs, ys)
    n = len(usable)
    shown = f"Pearson r = {r:.2f}" if r is not None else "Pearson r undefined"
    ax.set_title(f"c_HF vs RM score: {shown} (n = {n} policies)", fontsize=11)
    ax.set_xlabel("RM score (mean per-step r_HF over the policy's trajectories)")
    ax.set_ylabel("c_HF (human preference score)")
    ax.set_ylim(-1.1, 1.1)  # c_HF is in [-1, 1]: the same scale in every iteration
    ax.grid(True, alpha=0.3)
    task_handles = [
        Line2D([], [], marker="o", linestyle="", color=colour[t], markeredgecolor="black", label=t)
        for t in tasks
    ]
    kind_handles = [
        Line2D(
            [],
            [],
            marker=KIND_MARKERS.get(k, "o"),
            linestyle="",
            color="#bbbbbb",
            markeredgecolor="black",
            label=KIND_NAMES.get(k, k),
        )
        for k in kinds
    ]
    # Outside the axes: a legend inside would hide points in a corner.
    figure.legend(handles=task_handles, title="task", loc="outside right upper", fontsize=8, title_fontsize=8)
    figure.legend(handles=kind_handles, title="kind", loc="outside right lower", fontsize=8, title_fontsize=8)
    return _png(figure)
