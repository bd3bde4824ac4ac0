"""Tables and a plot of `scripts/finetune_stability.sh`'s results.

    .venv/bin/python scripts/finetune_stability_report.py RUN_DIR OUT_DIR

Reads each run's ``NAME-eval.jsonl`` (success on 256 fresh episodes, 95 % Wilson interval) and
``NAME-criteria.json`` (mean jerk and action rate over 32 deterministic rollouts), and writes
OUT_DIR/summary.json, OUT_DIR/finetune_stability.png and a markdown table on stdout.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

RUNS = (
    ("orig", "the original (no fine-tune)"),
    ("lr3e-5-e64", "lr 3e-5, 64 envs"),
    ("lr1e-4-e64", "lr 1e-4, 64 envs"),
    ("lr1e-4-e64-adam", "lr 1e-4, 64 envs, original's Adam"),
    ("lr1e-4-e256", "lr 1e-4, 256 envs"),
    ("lr1e-4-e256-long", "lr 1e-4, 256 envs, 0.8M steps"),
    ("lr3e-4-e256", "lr 3e-4, 256 envs"),
    ("lr3e-4-e256-adam", "lr 3e-4, 256 envs, original's Adam"),
)


def main() -> None:
    run_dir, out_dir = Path(sys.argv[1]), Path(sys.argv[2])
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, label in RUNS:
        eval_file, criteria_file = run_dir / f"{name}-eval.jsonl", run_dir / f"{name}-criteria.json"
        if not (eval_file.exists() and criteria_file.exists()):
            continue
        evaluation = json.loads(eval_file.read_text().splitlines()[0])
        criteria = json.loads(criteria_file.read_text())
        rows.append(
            {
                "run": name,
                "label": label,
                "env_steps": evaluation["env_steps"],
                "success": evaluation["success_rate"],
                "ci95": evaluation["ci95"],
                "return": evaluation["mean_return"],
                "jerk": criteria["jerk"],
                "action_rate": criteria["action_rate"],
            }
        )
    (out_dir / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), sharey=True)
    ys = list(range(len(rows)))[::-1]
    panels = (
        ("success", "deterministic success, 256 fresh episodes (95 % CI)"),
        ("jerk", "joint jerk (higher is smoother; ± s.e.)"),
        ("action_rate", "action rate (higher is smoother; ± s.e.)"),
    )
    for ax, (key, title) in zip(axes, panels, strict=True):
        for y, row in zip(ys, rows, strict=True):
            color = "0.4" if row["run"] == "orig" else "tab:blue"
            if key == "success":
                lo, hi = row["ci95"]
                ax.errorbar(
                    row["success"],
                    y,
                    xerr=[[row["success"] - lo], [hi - row["success"]]],
                    fmt="o",
                    color=color,
                )
            else:
                ax.errorbar(row[key]["mean"], y, xerr=row[key]["se"], fmt="o", color=color)
        if rows:
            reference = rows[0]["success"] if key == "success" else rows[0][key]["mean"]
            ax.axvline(reference, color="0.6", ls="--", lw=1)
        ax.set_title(title, fontsize=10)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(alpha=0.3)
    axes[0].set_yticks(ys, [row["label"] for row in rows])
    fig.suptitle(
        "Task-only fine-tunes of one HandOver original (seed 2, 1.5M env steps), 0.2M env steps each"
    )
    fig.tight_layout()
    fig.savefig(out_dir / "finetune_stability.png", dpi=110)

    print("| fine-tune | env steps | success (256 fresh episodes) | return | jerk | action rate |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        lo, hi = row["ci95"]
        print(
            f"| {row['label']} | {row['env_steps'] / 1e6:.2f}M | {row['success']:.3f} [{lo:.2f}, {hi:.2f}] | "
            f"{row['return']:.1f} | {row['jerk']['mean']:.5f} ± {row['jerk']['se']:.5f} | "
            f"{row['action_rate']['mean']:.4f} ± {row['action_rate']['se']:.4f} |"
        )


if __name__ == "__main__":
    main()
