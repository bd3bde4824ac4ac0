"""How many labels the reward model needs: pair selection (uniform, disagreement, entropy) and the
labeler noise model (none, mistake), measured as the RM's held-out accuracy against the teacher's
noiseless criterion after each round of labels (docs/label_efficiency.md).

    .venv/bin/python scripts/label_efficiency.py --out /work/runs/labels \
        --checkpoints 'tests/artifacts/competent-handover-*/checkpoints/iter_*' \
        --criteria jerk action_rate --seeds 0 1 2 --budgets 40 80 160 320 640

The pool: ``--rollouts`` sampled rollouts of every checkpoint matched by ``--checkpoints`` (a
``dexprefs train`` run's checkpoints are policies of every competence from the first to the last;
each checkpoint plays the part of one policy). Per seed, a quarter of the trajectories are held
out; the candidates are the pairs of the other trajectories from different checkpoints, as an
iteration's train candidates are pairs of different policies.

Per (arm, criterion, seed), a round adds labels up to the next budget: the first round draws
uniformly (the warm-up batch, the same draw for every arm of a seed); later rounds score the
candidates not yet asked with the RM of the previous round and pick them with the product's
``worker.training.rm.selection.choose`` (``uniform_share`` 0.25 for the scored arms). Each pair is
shown with a random side and answered by a synthetic teacher (``dexprefs.teachers.noise.Teacher``,
B-Pref's models); the arms of several teachers answer round-robin. The RM is the product's trainer
(``train_ensemble`` of 3 members for the selection arms, so that disagreement has members to
disagree and every selection arm is judged on the same kind of model; one RM for the
labeler-model arms), trained from scratch on every label so far. It is scored on the held-out
pairs with ``dexprefs.simulate.measures.heldout_accuracy``, the measure ``dexprefs simulate``
reports.

This runs the selection and the RM in one process instead of through an iteration's HTTP labeling
queue: an iteration trains policies before every batch, and a curve needs many batches. The code
that picks and learns is the same; the orchestrator's path to it is tested in
``tests/worker/test_pair_selection*.py``.

Each finished round is appended to ``OUT/rounds.jsonl`` and skipped when the command runs again, so
a killed study resumes. ``OUT/summary.json``, ``summary.md`` and one curve plot per criterion are
rewritten at the end; the last line printed is one JSON object (labels disagreement needs to reach
``--target`` against uniform's).
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dexprefs.simulate.measures import heldout_accuracy  # noqa: E402
from dexprefs.teachers.noise import Teacher  # noqa: E402

UNIFORM_SHARE = 0.25
"""The scored arms' share of each round still drawn uniformly (the product's default)."""
ENSEMBLE = 3
HELDOUT_SHARE = 0.25


@dataclass(frozen=True)
class Arm:
    name: str
    strategy: str
    labeler_model: str
    teachers: tuple[str, ...]
    """Keys of `teachers_for`, answering round-robin."""


ARMS: dict[str, Arm] = {
    arm.name: arm
    for arm in (
        Arm("uniform", "uniform", "none", ("oracle",)),
        Arm("disagreement", "disagreement", "none", ("oracle",)),
        Arm("entropy", "entropy", "none", ("oracle",)),
        Arm("noisy-none", "uniform", "none", ("oracle", "eps0.2", "eps0.4-myopic")),
        Arm("noisy-mistake", "uniform", "mistake", ("oracle", "eps0.2", "eps0.4-myopic")),
    )
}
NOMINAL_EPS = {"oracle": 0.0, "eps0.2": 0.2, "eps0.4-myopic": 0.4}


def teachers_for(criterion: str, seed: int) -> dict[str, Teacher]:
    """The issue's three teachers: an oracle, a 20 % mistake teacher and a 40 % mistake teacher who
    is also myopic (B-Pref's gamma 0.9: the last steps weigh most)."""
    return {
        "oracle": Teacher(criterion=criterion, seed=seed),
        "eps0.2": Teacher(criterion=criterion, eps=0.2, seed=seed + 1),
        "eps0.4-myopic": Teacher(criterion=criterion, eps=0.4, gamma=0.9, seed=seed + 2),
    }


# ----------------------------------------------------------------------------- the pool
def build_pool(checkpoints: list[Path], task: str, rollouts: int, folder: Path) -> list[dict[str, Any]]:
    """Sampled rollouts of each checkpoint as ``{"id", "policy_id", "task", "path"}`` rows; a
    checkpoint's rollouts already on disk are reused."""
    from worker.training.ppo.collect import collect_trajectories

    rows: list[dict[str, Any]] = []
    for index, checkpoint in enumerate(checkpoints):
        out = folder / f"policy-{index:02d}-{checkpoint.name}"
        paths = sorted(out.glob("*.npz"))
        if len(paths) < rollouts:
            collected = collect_trajectories(
                checkpoint, task, out, num_rollouts=rollouts, deterministic=False, seed=1000 + index
            )
            paths = [Path(row["path"]) for row in collected]
        for path in paths[:rollouts]:
            rows.append({"id": len(rows), "policy_id": index, "task": task, "path": str(path)})
    return rows


def load_arrays(rows: list[dict[str, Any]]) -> dict[int, dict[str, np.ndarray]]:
    out = {}
    for row in rows:
        with np.load(row["path"]) as npz:
            out[row["id"]] = {"joint_pos": npz["joint_pos"], "actions": npz["actions"]}
    return out


def split(rows: list[dict[str, Any]], seed: int) -> tuple[list[int], list[int]]:
    """(train trajectory ids, held-out ids): a quarter of each policy's rollouts held out."""
    rng = np.random.default_rng([seed, 0x5EED])
    train: list[int] = []
    held: list[int] = []
    for policy in sorted({row["policy_id"] for row in rows}):
        ids = [row["id"] for row in rows if row["policy_id"] == policy]
        rng.shuffle(ids)
        cut = max(1, round(HELDOUT_SHARE * len(ids)))
        held += ids[:cut]
        train += ids[cut:]
    return sorted(train), sorted(held)


def candidates_of(train: list[int], policy_of: dict[int, int]) -> list[tuple[int, int]]:
    return [(a, b) for i, a in enumerate(train) for b in train[i + 1 :] if policy_of[a] != policy_of[b]]


# ----------------------------------------------------------------------------- one arm
def rm_trajectory(tid: int, arrays: dict[int, dict[str, np.ndarray]]) -> Any:
    from worker.training.rm.windows import Trajectory

    a = arrays[tid]
    return Trajectory(a["joint_pos"].astype(np.float32), a["actions"].astype(np.float32), key=tid)


def answer(teacher: Teacher, rng: np.random.Generator, scores: dict[int, float], a: int, b: int) -> str:
    """The teacher's answer resolved to ``a`` / ``b`` / ``not_sure``, with a shown on a random side."""
    a_left = bool(rng.random() < 0.5)
    left, right = (a, b) if a_left else (b, a)
    decision = teacher.decide(scores[left], scores[right], rng)
    if decision in ("not_sure", "skip"):
        return "not_sure"
    return "a" if (decision == "left") == a_left else "b"


def run_arm(
    arm: Arm,
    criterion: str,
    seed: int,
    budgets: list[int],
    rows: list[dict[str, Any]],
    arrays: dict[int, dict[str, np.ndarray]],
    rm_config: dict[str, Any],
    done: dict[int, dict[str, Any]],
    record: Any,
) -> None:
    """Every round of one arm not in ``done`` (keyed by its budget), each passed to ``record``. A
    round's RM starts from the previous round's (as an iteration's RM starts from its parent's), so
    an arm cut short is run again from its first round, recording only what is missing."""
    if all(budget in done for budget in budgets):
        return
    import torch

    from worker.training.rm.config import RMTrainConfig
    from worker.training.rm.model import step_rewards
    from worker.training.rm.selection import candidate_probabilities, choose, selection_scores
    from worker.training.rm.windows import LabelledPair

    policy_of = {row["id"]: row["policy_id"] for row in rows}
    train, held = split(rows, seed)
    candidates = candidates_of(train, policy_of)
    teachers = teachers_for(criterion, seed)
    truth = {tid: Teacher(criterion=criterion).score(a) for tid, a in arrays.items()}
    judged = {name: {tid: t.score(a) for tid, a in arrays.items()} for name, t in teachers.items()}
    rng = {name: np.random.default_rng([seed, i, 0xA115]) for i, name in enumerate(teachers)}
    trajectories = {tid: rm_trajectory(tid, arrays) for tid in train + held}
    config = RMTrainConfig.from_dict(rm_config | {"labeler_model": arm.labeler_model, "seed": seed})
    held_rows = {tid: {"task": rows[tid]["task"], "policy_id": policy_of[tid]} for tid in held}

    asked: list[int] = []  # indices into candidates, in the order they were asked
    labels: list[Any] = []
    model = None
    for round_index, budget in enumerate(budgets):
        wanted = min(budget, len(candidates)) - len(asked)
        taken = set(asked)
        left = [i for i in range(len(candidates)) if i not in taken]
        if round_index == 0 or arm.strategy == "uniform" or model is None:
            order = np.random.default_rng([seed, round_index, 0xD4A3]).permutation(len(left))
            picked = [left[j] for j in order[:wanted]]
        else:
            ids = sorted({t for i in left for t in candidates[i]})
            position = {tid: k for k, tid in enumerate(ids)}
            probabilities = candidate_probabilities(
                model,
                [trajectories[t] for t in ids],
                [(position[candidates[i][0]], position[candidates[i][1]]) for i in left],
            )
            scores = selection_scores(probabilities, arm.strategy)  # type: ignore[arg-type]
            chosen = choose(["all"] * len(left), scores, wanted, UNIFORM_SHARE, seed * 1000 + round_index)
            picked = [left[j] for j, _ in chosen]
        for i in picked:
            a, b = candidates[i]
            name = arm.teachers[len(labels) % len(arm.teachers)]
            choice = answer(teachers[name], rng[name], judged[name], a, b)
            labels.append(LabelledPair(i, trajectories[a], trajectories[b], choice, labeler=name))  # type: ignore[arg-type]
        asked += picked
        started = time.time()
        model, estimates = _train(arm, labels, config, seed, model)
        if budget in done:
            continue  # recorded before a kill; trained again because the later rounds start from it
        with torch.no_grad():
            rm_scores = {
                tid: float(step_rewards(model, arrays[tid]["joint_pos"], arrays[tid]["actions"]).mean())
                for tid in held
            }
        accuracy, pairs = heldout_accuracy(held_rows, truth, rm_scores, set())
        record(
            {
                "arm": arm.name, "criterion": criterion, "seed": seed, "labels": len(labels),
                "decisive": sum(label.choice != "not_sure" for label in labels),
                "accuracy": accuracy, "heldout_pairs": pairs, "candidates": len(candidates),
                "eps": estimates, "seconds": round(time.time() - started, 1),
            }
        )  # fmt: skip


def _train(arm: Arm, labels: list[Any], config: Any, seed: int, previous: Any) -> tuple[Any, Any]:
    """The round's RM (an ensemble for the selection arms), warm-started from ``previous`` (the
    last round's, None in the first), and with a labeler model each teacher's estimated flip
    probability."""
    import torch

    from worker.training.rm.ensemble import train_ensemble
    from worker.training.rm.trainer import train_reward_model

    torch.manual_seed(seed)
    if arm.labeler_model == "none" and len(arm.teachers) == 1:
        parents = None if previous is None else list(previous.members)
        result = train_ensemble(labels, k=ENSEMBLE, config=config, parents=parents)
        return result.ensemble, None
    result = train_reward_model(labels, config, parent=previous)
    estimates = result.labeler_estimates
    if estimates is None:
        return result.model.eval(), None
    parameter = estimates["parameter"]
    return result.model.eval(), {row["labeler_id"]: row[parameter] for row in estimates["labelers"]}


# ----------------------------------------------------------------------------- summary
def labels_to_reach(points: list[tuple[int, float]], target: float) -> float | None:
    """The label count where the curve ``[(labels, accuracy)]`` first reaches ``target``, linearly
    interpolated between rounds; None when it never does."""
    previous: tuple[int, float] | None = None
    for labels, accuracy in sorted(points):
        if accuracy >= target:
            if previous is None or previous[1] >= target:
                return float(labels)
            (x0, y0), (x1, y1) = previous, (labels, accuracy)
            return x0 + (target - y0) * (x1 - x0) / (y1 - y0)
        previous = (labels, accuracy)
    return None


def summarise(records: list[dict[str, Any]], target: float) -> dict[str, Any]:
    """Mean and standard error over seeds per (criterion, arm, labels), and the labels each arm's
    mean curve needs to reach ``target``."""
    curves: dict[str, dict[str, list[dict[str, Any]]]] = {}
    keys = sorted({(r["criterion"], r["arm"], r["labels"]) for r in records if r["accuracy"] is not None})
    for criterion, arm, labels in keys:
        cell = [r for r in records if (r["criterion"], r["arm"], r["labels"]) == (criterion, arm, labels)]
        values = np.array([r["accuracy"] for r in cell], dtype=float)
        eps: dict[str, float] = {}
        for name in NOMINAL_EPS:
            found = [r["eps"][name] for r in cell if r.get("eps") and name in r["eps"]]
            if found:
                eps[name] = float(np.mean(found))
        curves.setdefault(criterion, {}).setdefault(arm, []).append(
            {
                "labels": labels, "accuracy": float(values.mean()), "seeds": len(cell),
                "stderr": float(values.std(ddof=1) / math.sqrt(len(cell))) if len(cell) > 1 else None,
                **({"eps": eps} if eps else {}),
            }
        )  # fmt: skip
    reach = {
        criterion: {
            arm: labels_to_reach([(p["labels"], p["accuracy"]) for p in points], target)
            for arm, points in arms.items()
        }
        for criterion, arms in curves.items()
    }
    levels = sorted({0.75, 0.8, target})
    by_level = {
        criterion: {
            arm: {
                f"{level:.2f}": labels_to_reach([(p["labels"], p["accuracy"]) for p in points], level)
                for level in levels
            }
            for arm, points in arms.items()
        }
        for criterion, arms in curves.items()
    }
    return {"target": target, "curves": curves, "labels_to_target": reach, "labels_to_level": by_level}


def plot(summary: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for criterion, arms in summary["curves"].items():
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        for ax, group, title in (
            (axes[0], ("uniform", "disagreement", "entropy"), "pair selection (oracle teacher)"),
            (
                axes[1],
                ("noisy-none", "noisy-mistake"),
                "labeler model (three teachers, eps 0 / 0.2 / 0.4 myopic)",
            ),
        ):
            for arm in group:
                points = arms.get(arm)
                if not points:
                    continue
                x = [p["labels"] for p in points]
                y = [p["accuracy"] for p in points]
                err = [p["stderr"] or 0.0 for p in points]
                ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=arm)
            ax.axhline(summary["target"], color="grey", linestyle=":", linewidth=1)
            ax.set_xscale("log")
            ax.set_xlabel("labels")
            ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_ylabel(f"held-out accuracy on the noiseless {criterion}")
        fig.tight_layout()
        path = out / f"label_efficiency_{criterion}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def markdown(summary: dict[str, Any]) -> str:
    lines = []
    for criterion, arms in summary["curves"].items():
        budgets = sorted({p["labels"] for points in arms.values() for p in points})
        levels = list(next(iter(summary["labels_to_level"][criterion].values())))
        lines += [
            f"### {criterion}",
            "",
            "| arm | "
            + " | ".join(f"{b} labels" for b in budgets)
            + " | "
            + " | ".join(f"labels to {float(level):.0%}" for level in levels)
            + " |",
        ]
        lines.append("|---" * (len(budgets) + len(levels) + 1) + "|")
        for arm, points in arms.items():
            by = {p["labels"]: p for p in points}
            cells = []
            for b in budgets:
                p = by.get(b)
                if p is None:
                    cells.append("")
                else:
                    err = f" ± {p['stderr']:.3f}" if p["stderr"] is not None else ""
                    cells.append(f"{p['accuracy']:.3f}{err}")
            reach = summary["labels_to_level"][criterion][arm]
            needed = ["not reached" if reach[level] is None else f"{reach[level]:.0f}" for level in levels]
            lines.append(f"| {arm} | " + " | ".join(cells + needed) + " |")
        eps_rows = [(p["labels"], p["eps"]) for p in arms.get("noisy-mistake", []) if "eps" in p]
        if eps_rows:
            lines += ["", "`mistake` estimates (mean over seeds; nominal 0 / 0.2 / 0.4):", ""]
            lines += [
                f"- {labels} labels: " + ", ".join(f"{k} {v:.3f}" for k, v in eps.items())
                for labels, eps in eps_rows
            ]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--checkpoints", required=True, help="glob of checkpoint folders (one policy each)")
    parser.add_argument("--task", default="HandOver")
    parser.add_argument("--rollouts", type=int, default=12)
    parser.add_argument("--criteria", nargs="+", default=["jerk", "action_rate"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--budgets", nargs="+", type=int, default=[40, 80, 160, 320, 640])
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    parser.add_argument("--target", type=float, default=0.85)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (one per study on 2 cores)")
    parser.add_argument(
        "--rm", type=json.loads, default={"max_steps": 250, "batch_size": 256, "eval_every": 50, "lr_step_size": 125, "early_stopping": False},
        help="RMTrainConfig fields as JSON",
    )  # fmt: skip
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    checkpoints = sorted(Path(p) for p in glob.glob(args.checkpoints))
    if len(checkpoints) < 2:
        print(
            f"--checkpoints: {args.checkpoints!r} matches {len(checkpoints)} folder(s); need at least 2",
            file=sys.stderr,
        )
        return 2
    if sorted(args.budgets) != args.budgets or args.budgets[0] < 1:
        print("--budgets: give increasing label counts >= 1", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    rows = build_pool(checkpoints, args.task, args.rollouts, args.out / "pool")
    arrays = load_arrays(rows)
    log = args.out / "rounds.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []

    def record(row: dict[str, Any]) -> None:
        records.append(row)
        with log.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(
            f"{row['criterion']:>12} {row['arm']:>14} seed {row['seed']} {row['labels']:>5} labels: "
            f"accuracy {row['accuracy']:.3f} on {row['heldout_pairs']} pairs ({row['seconds']} s)"
            + (f" eps {row['eps']}" if row["eps"] else ""),
            flush=True,
        )

    for criterion in args.criteria:
        for seed in args.seeds:
            for name in args.arms:
                done = {
                    r["labels"]: r
                    for r in records
                    if (r["arm"], r["criterion"], r["seed"]) == (name, criterion, seed)
                }
                run_arm(ARMS[name], criterion, seed, args.budgets, rows, arrays, args.rm, done, record)
    summary = summarise(records, args.target) | {
        "pool": {
            "checkpoints": [str(c) for c in checkpoints],
            "trajectories": len(rows),
            "rollouts": args.rollouts,
        },
        "rm": args.rm,
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    (args.out / "summary.md").write_text(markdown(summary))
    plot(summary, args.out)
    reach = [summary["labels_to_target"][c] for c in args.criteria if c in summary["labels_to_target"]]
    pairs = [(r.get("disagreement"), r.get("uniform")) for r in reach]
    finite = [(d, u) for d, u in pairs if d is not None and u is not None]
    value = float(np.mean([d for d, _ in finite])) if finite else None
    baseline = float(np.mean([u for _, u in finite])) if finite else None
    print(
        json.dumps(
            {
                "metric": f"labels_to_{args.target:.2f}_disagreement", "value": value, "baseline": baseline,
                "ratio": (value / baseline) if value and baseline else None, "unit": "labels",
            }
        )
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
