"""The simulation's report from its records: the one-line summary per iteration, ``summary.md``
and the plots (``rm_accuracy.png``, ``preference.png``, ``criteria.png``)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from dexprefs.simulate.measures import binomial_p_at_least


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


def _finetuned_set(record: dict[str, Any], teacher: str) -> dict[str, Any] | None:
    """A teacher's criterion over the fine-tuned trajectories of a record's own iteration: the
    set's mean with its standard error over trajectories, and the spread over its policies."""
    t = record["teachers"][teacher]
    own = [
        row
        for row in t["criterion_by_policy"]
        if row["iteration_id"] == record["iteration_id"] and row["kind"] != "original"
    ]
    if not own:
        return None
    n = sum(row["trajectories"] for row in own)
    mean = sum(row["mean"] * row["trajectories"] for row in own) / n
    sets = [
        row
        for row in t["criterion_by_set"]
        if row["iteration_id"] == record["iteration_id"] and row["kind"] != "original"
    ]
    # Population std of all the set's trajectories, pooled over tasks (one task in practice).
    variance = sum(row["trajectories"] * (row["std"] ** 2 + (row["mean"] - mean) ** 2) for row in sets) / n
    policy_means = np.array([row["mean"] for row in own])
    return {
        "mean": mean,
        "sem_trajectories": float(np.sqrt(variance / n)),
        "sem_policies": float(policy_means.std(ddof=1) / np.sqrt(len(own))) if len(own) > 1 else None,
        "policies": len(own),
        "trajectories": n,
    }


def _fine_tuned_by_lineage(record: dict[str, Any], teacher: str) -> dict[tuple[str, int], dict[str, Any]]:
    """The record's own fine-tuned policies' criterion rows by (task, seed): one original's lineage,
    since a fine-tune keeps its parent's seed. Rows without a seed (older summaries) are left out."""
    return {
        (row["task"], int(row["seed"])): row
        for row in record["teachers"][teacher]["criterion_by_policy"]
        if row["iteration_id"] == record["iteration_id"]
        and row["kind"] != "original"
        and row.get("seed") is not None
    }


def paired_difference(main: dict[str, Any], arm: dict[str, Any], teacher: str) -> dict[str, Any] | None:
    """The main chain's fine-tuned criterion minus the arm's, paired by original: for each (task,
    seed) both chains fine-tuned, ``d_i = mean_main_i - mean_arm_i`` over their trajectories; returns
    ``mean(d)``, its standard error ``std(d, ddof=1) / sqrt(n)`` (None for one pair), the n
    differences and their lineages. Pairing removes the spread between originals, which dominates
    the unpaired standard error over seeds. None when no lineage is in both."""
    ours, theirs = _fine_tuned_by_lineage(main, teacher), _fine_tuned_by_lineage(arm, teacher)
    shared = sorted(set(ours) & set(theirs))
    if not shared:
        return None
    d = np.array([ours[key]["mean"] - theirs[key]["mean"] for key in shared])
    return {
        "pairs": len(shared),
        "mean": float(d.mean()),
        "se": float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else None,
        "differences": [float(x) for x in d],
        "lineages": [{"task": task, "seed": seed} for task, seed in shared],
    }


def arm_comparisons(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Per arm, iteration and teacher: the main chain's fine-tuned criterion minus the arm's, at the
    same iteration (equal fine-tuning budget; higher is more human-like to the teacher), with the
    standard error of the difference over trajectories and over policies (seeds), and the same
    difference paired by original (``paired``, see ``paired_difference``)."""
    main = {r["k"]: r for r in summary["iterations"]}
    out = []
    for name, records in summary.get("arms", {}).items():
        for arm_record in records:
            ours = main.get(arm_record["k"])
            if ours is None:
                continue
            for teacher in arm_record["teachers"]:
                a, b = _finetuned_set(ours, teacher), _finetuned_set(arm_record, teacher)
                if a is None or b is None:
                    continue
                by_policies = (
                    float(np.hypot(a["sem_policies"], b["sem_policies"]))
                    if a["sem_policies"] is not None and b["sem_policies"] is not None
                    else None
                )
                out.append(
                    {
                        "arm": name,
                        "k": arm_record["k"],
                        "teacher": teacher,
                        "criterion": arm_record["teachers"][teacher]["criterion"],
                        "main": a,
                        "arm_set": b,
                        "difference": a["mean"] - b["mean"],
                        "se_trajectories": float(np.hypot(a["sem_trajectories"], b["sem_trajectories"])),
                        "se_policies": by_policies,
                        "paired": paired_difference(ours, arm_record, teacher),
                    }
                )
    return out


def _arm_markdown(summary: dict[str, Any]) -> list[str]:
    arms = summary.get("arms") or {}
    if not any(arms.values()):
        return []
    lines = ["", "## Baseline arms at equal budget (the main chain's fine-tuning budget and RM)", ""]
    lines += [
        "| iteration | arm | teacher | fine-tuned | Original | Not Sure | labels | success, fine-tuned |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, records in arms.items():
        for r in records:
            success = "; ".join(_mean_std(row["finetuned"]) for row in r["success"])
            for teacher, t in r["teachers"].items():
                p = t["preference"] or {}
                lines.append(
                    f"| {r['k']} | {name} | {teacher} | {_pct(p.get('policy_rm'))} | {_pct(p.get('original'))} | "
                    f"{_pct(p.get('not_sure'))} | {p.get('labels', 0)} | {success} |"
                )
    comparisons = arm_comparisons(summary)
    if comparisons:
        lines += [
            "",
            "The main chain's fine-tuning (its finetune config) against each arm on each teacher's criterion (higher is better):",
            "",
        ]
        lines += [
            "| iteration | arm | teacher | criterion | Policy+RM | arm | difference | s.e. (trajectories) | s.e. (seeds) "
            "| paired by original: mean (s.e., pairs) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in comparisons:
            seeds = "–" if c["se_policies"] is None else f"{c['se_policies']:.3g}"
            lines.append(
                f"| {c['k']} | {c['arm']} | {c['teacher']} | {c['criterion']} | {c['main']['mean']:.4g} | "
                f"{c['arm_set']['mean']:.4g} | {c['difference']:+.3g} | {c['se_trajectories']:.3g} | {seeds} | "
                f"{_paired_cell(c.get('paired'))} |"
            )
    return lines


def _paired_cell(paired: dict[str, Any] | None) -> str:
    if paired is None:
        return "–"
    se = "–" if paired["se"] is None else f"{paired['se']:.3g}"
    return f"{paired['mean']:+.3g} ({se}, {paired['pairs']})"


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g}"


def _binomial_cells(row: dict[str, Any]) -> str:
    """``decisive | p`` of a preference row given as fractions of ``labels``."""
    labels = int(row.get("labels") or 0)
    wins = round((row.get("policy_rm") or 0.0) * labels)
    decisive = wins + round((row.get("original") or 0.0) * labels)
    if not decisive:
        return "0 | –"
    return f"{decisive} | {binomial_p_at_least(wins, decisive):.2g}"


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
        "| iteration | task | seen | the paper's split | Policy+RM | Original | Not Sure | labels | decisive | p (one-sided) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        pref = r["preference"]
        if not r["labels"]["eval"]:
            continue
        for row in pref["tasks"]:
            lines.append(
                f"| {r['k']} | {row['task']} | {row['seen']} | {row.get('paper') or '-'} | "
                f"{_pct(row['policy_rm'])} | {_pct(row['original'])} | "
                f"{_pct(row['not_sure'])} | {row['labels']} | {_binomial_cells(row)} |"
            )
        for group in ("seen", "unseen", "paper_seen", "paper_unseen", "total"):
            g = pref.get(group)
            if g and g["labels"]:
                lines.append(
                    f"| {r['k']} | **{group.replace('_', ' ')}** | | | {_pct(g['policy_rm'])} | {_pct(g['original'])} | "
                    f"{_pct(g['not_sure'])} | {g['labels']} | {_binomial_cells(g)} |"
                )
    lines += [
        "",
        "p: the one-sided binomial test of Policy+RM against a fair coin on the decisive (not Not Sure) labels.",
    ]
    lines += ["", "## Success rate (mean ± std over seeds)", ""]
    lines += ["| iteration | task | original | fine-tuned |", "|---|---|---|---|"]
    for r in summary["iterations"]:
        for row in r["success"]:
            o, f = row["original"], row["finetuned"]
            lines.append(f"| {r['k']} | {row['task']} | {_mean_std(o)} | {_mean_std(f)} |")
    lines += ["", "## c_HF against the RM score per policy set (all labels on the iteration's pairs)", ""]
    lines += [
        "| iteration | task | set | c_HF | decisive comparisons | RM score |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary["iterations"]:
        for row in r.get("consistency_sets", []):
            lines.append(
                f"| {r['k']} | {row['task']} | {row['kind']} | {_number(row['c_hf'])} | {row['comparisons']} | "
                f"{_number(row['rm_score'])} |"
            )
    lines += [
        "",
        "## Diversity: mean pairwise distance between trajectories of different policies of a set",
        "",
    ]
    lines += ["| iteration | task | set | distance | policies | trajectories |", "|---|---|---|---|---|---|"]
    for r in summary["iterations"]:
        for row in r.get("diversity", []):
            lines.append(
                f"| {r['k']} | {row['task']} | {row['kind']} | {_number(row['mean_pairwise_distance'])} | "
                f"{row['policies']} | {row['trajectories']} |"
            )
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
    lines += _arm_markdown(summary)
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
