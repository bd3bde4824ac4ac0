"""Run `dexprefs simulate` on the e2e test's config with some fields changed, and print the numbers.

    .venv/bin/python scripts/simulate_variant.py NAME '{"finetune": {"beta": 20}}' [--criterion jerk]

The config is the iteration of `docs/results/smoke.json` (the e2e test's); each top-level key of the JSON replaces that
key, except that dict values are merged into the dict already there. Two iterations, one oracle
teacher, a fresh embedded database and broker under `/tmp/dexprefs-variants/NAME` (removed first).
Prints, per iteration: the RM's held-out accuracy (all pairs, within one policy, across policies),
the teacher's preference on the eval batch, the criterion per policy set, and each fine-tuned
policy against its parent. These are the runs behind the tables of
`docs/experiments/2026-12-14-loop-before-competent-originals/README.md`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SMOKE = json.loads((ROOT / "docs" / "results" / "smoke.json").read_text())
TINY = SMOKE["iteration"]
CRITERION = SMOKE["teachers"][0].split("criterion=")[1]


def merged_config(overrides: dict[str, Any]) -> dict[str, Any]:
    config = json.loads(json.dumps(TINY))
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(config.get(key), dict):
            config[key].update(value)
        else:
            config[key] = value
    return config


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name")
    parser.add_argument("overrides", nargs="?", default="{}")
    parser.add_argument("--criterion", default=CRITERION)
    parser.add_argument("--iterations", type=int, default=2)
    args = parser.parse_args()

    root = Path("/tmp/dexprefs-variants") / args.name
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    config = merged_config(json.loads(args.overrides))
    simulation = {
        "iterations": args.iterations,
        "teachers": [f"name=oracle,criterion={args.criterion}"],
        "iteration": config,
    }
    (root / "simulate.json").write_text(json.dumps(simulation, indent=2))
    env = {k: v for k, v in os.environ.items() if not k.startswith("DEXPREFS_")} | {
        "DEXPREFS_DATABASE_URL": f"sqlite:///{root}/db.sqlite",
        "DEXPREFS_BROKER_URL": f"sqla+sqlite:///{root}/broker.sqlite",
        "DEXPREFS_RESULT_BACKEND": f"db+sqlite:///{root}/results.sqlite",
        "DEXPREFS_ARTIFACTS_DIR": f"{root}/artifacts",
    }
    started = time.monotonic()
    command = [sys.executable, "-m", "dexprefs.cli", "simulate", "--config", str(root / "simulate.json")]
    run = subprocess.run(
        [*command, "--out", str(root / "out")], cwd=ROOT, env=env, capture_output=True, text=True
    )
    print(
        f"{args.name} {args.criterion} {args.overrides}: exit {run.returncode}, {time.monotonic() - started:.0f} s"
    )
    if run.returncode:
        print(run.stderr[-3000:])
        return 1
    summary = json.loads((root / "out" / "summary.json").read_text())
    for record in summary["iterations"]:
        t = record["teachers"]["oracle"]
        within, across = t["rm_heldout_within_policy"], t["rm_heldout_across_policies"]
        print(
            f"  iteration {record['k']}: RM held-out {_pct(t['rm_heldout_accuracy'])} of {t['rm_heldout_pairs']}"
            f" (within one policy {_pct(within['accuracy'])} of {within['pairs']},"
            f" across {_pct(across['accuracy'])} of {across['pairs']}); eval preference {t['preference']}"
        )
        for row in t["criterion_by_set"]:
            print(
                f"    set {row['kind']} (it. {row['iteration_id']}): {row['mean']:.4f} ± {row['std']:.4f} std"
            )
        by_id = {row["policy_id"]: row for row in t["criterion_by_policy"]}
        for row in by_id.values():
            parent = by_id.get(row["parent_id"])
            if parent is not None:
                print(
                    f"    policy {parent['policy_id']} -> {row['policy_id']}: {parent['mean']:.4f} ± {parent['sem']:.4f}"
                    f" -> {row['mean']:.4f} ± {row['sem']:.4f} ({row['mean'] - parent['mean']:+.4f})"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
