"""The simulation's report from its records: the one-line summary per iteration, ``summary.md``
and the plots (``rm_accuracy.png``, ``preference.png``, ``criteria.png``)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def summary_line(record: dict[str, Any]) -> str:
    parts = [f"iteration {record['k']} done in {record['wall_clock']['to_evaluated_s']:.0f} s"]
    for name, t in record["teachers"].items():
        within = t["rm_heldout_within_policy"]
        parts.append(
            f"{name}: RM held-out {_pct(t['rm_heldout_accuracy'])} on {t['rm_heldout_pairs']} pairs"
            f" ({_pct(within['accuracy'])} of {within['pairs']} within one policy)"
        )
        if t["preference"]:
            p = t["preference"]
            parts.append(
                f"Policy+RM {_pct(p['policy_rm'])} / Original {_pct(p['original'])} / Not Sure {_pct(p['not_sure'])}"
            )
    return " · ".join(parts)


def _mean_std(s: dict[str, Any] | None) -> str:
    return "–" if not s or s["mean"] is None else f"{s['mean']:.2f} ± {s['std']:.2f} ({s['seeds']})"


def summary_markdown(summary: dict[str, Any]) -> str:
    lines = ["# Simulation summary", ""]
    lines += ["## Reward model held-out accuracy against each teacher's criterion (no noise)", ""]
    names = list(summary["teachers"])
    lines += [
        "| iteration | RM | labels (train) | " + " | ".join(names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for r in summary["iterations"]:
        rm = r["reward_model"] or {}
        cells = [
            f"{_pct(r['teachers'][n]['rm_heldout_accuracy'])} ({r['teachers'][n]['rm_heldout_pairs']} pairs)"
            for n in names
        ]
        lines.append(
            f"| {r['k']} | {rm.get('id')} (val {_pct(rm.get('val_accuracy'))}) | {r['labels']['train']['in']} | "
            + " | ".join(cells)
            + " |"
        )
    lines += ["", "## Preference, Policy+RM vs Original (eval batch, all teachers)", ""]
    lines += [
        "| iteration | task | seen | Policy+RM | Original | Not Sure | labels |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        pref = r["preference"]
        if not r["labels"]["eval"]:
            continue
        for row in pref["tasks"]:
            lines.append(
                f"| {r['k']} | {row['task']} | {row['seen']} | {_pct(row['policy_rm'])} | {_pct(row['original'])} | {_pct(row['not_sure'])} | {row['labels']} |"
            )
        for group in ("seen", "unseen", "total"):
            g = pref[group]
            if g["labels"]:
                lines.append(
                    f"| {r['k']} | **{group}** | | {_pct(g['policy_rm'])} | {_pct(g['original'])} | {_pct(g['not_sure'])} | {g['labels']} |"
                )
    lines += ["", "## Success rate (mean ± std over seeds)", ""]
    lines += ["| iteration | task | original | fine-tuned |", "|---|---|---|---|"]
    for r in summary["iterations"]:
        for row in r["success"]:
            o, f = row["original"], row["finetuned"]
            lines.append(f"| {r['k']} | {row['task']} | {_mean_std(o)} | {_mean_std(f)} |")
    lines += ["", "## Each teacher's criterion per policy set (higher = more human-like to that teacher)", ""]
    lines += [
        "| iteration | teacher | criterion | task | set | mean ± std | trajectories |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        for name, t in r["teachers"].items():
            for row in t["criterion_by_set"]:
                lines.append(
                    f"| {r['k']} | {name} | {t['criterion']} | {row['task']} | {row['kind']} (it. {row['iteration_id']}) | "
                    f"{row['mean']:.4g} ± {row['std']:.2g} | {row['trajectories']} |"
                )
    lines += ["", "## Fine-tuned policies against the policy each started from", ""]
    lines += [
        "| iteration | teacher | task | policy | parent | parent's criterion | criterion (± s.e.) | change |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        for name, t in r["teachers"].items():
            by_id = {row["policy_id"]: row for row in t["criterion_by_policy"]}
            for row in by_id.values():
                parent = by_id.get(row["parent_id"])
                if parent is None:
                    continue
                lines.append(
                    f"| {r['k']} | {name} | {row['task']} | {row['policy_id']} ({row['kind']}) | {parent['policy_id']} | "
                    f"{parent['mean']:.4g} ± {parent['sem']:.2g} | {row['mean']:.4g} ± {row['sem']:.2g} | "
                    f"{row['mean'] - parent['mean']:+.3g} |"
                )
    lines += [
        "",
        "## Wall clock (s)",
        "",
        "| iteration | to labeling | to done | to evaluated | busy per job kind |",
        "|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        w = r["wall_clock"]
        lines.append(
            f"| {r['k']} | {w['to_labeling_s']} | {w['to_done_s']} | {w['to_evaluated_s']} | {r['jobs_busy_s']} |"
        )
    return "\n".join(lines) + "\n"


def write_plots(summary: dict[str, Any], out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = summary["iterations"]
    names = list(summary["teachers"])
    ks = [r["k"] for r in records]

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for name in names:
        ax.plot(ks, [r["teachers"][name]["rm_heldout_accuracy"] for r in records], marker="o", label=name)
    ax.axhline(0.5, color="grey", lw=0.8, ls=":")
    ax.set(
        xlabel="iteration", ylabel="held-out accuracy", ylim=(0, 1), title="RM vs each teacher's criterion"
    )
    ax.set_xticks(ks)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "rm_accuracy.png", dpi=110)
    plt.close(fig)

    evaluated = [r for r in records if r["labels"]["eval"]]
    if evaluated:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        bottoms = np.zeros(len(evaluated))
        for key, colour in (("policy_rm", "#2b8a3e"), ("original", "#c92a2a"), ("not_sure", "#adb5bd")):
            values = np.array([r["preference"]["total"][key] or 0.0 for r in evaluated])
            ax.bar(
                [str(r["k"]) for r in evaluated],
                values,
                bottom=bottoms,
                color=colour,
                label=key.replace("_", " "),
            )
            bottoms += values
        ax.set(
            xlabel="iteration", ylabel="fraction of eval labels", ylim=(0, 1), title="Policy+RM vs Original"
        )
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / "preference.png", dpi=110)
        plt.close(fig)

    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        series: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for r in records:
            for row in r["teachers"][name]["criterion_by_set"]:
                series[f"{row['task']} {row['kind']}"].append((r["k"], row["mean"]))
        for label, points in sorted(series.items()):
            ax.plot(*zip(*points, strict=True), marker="o", label=label)
        ax.set(xlabel="iteration", title=f"{name}: {records[0]['teachers'][name]['criterion']}")
        ax.set_xticks(ks)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "criteria.png", dpi=110)
    plt.close(fig)
