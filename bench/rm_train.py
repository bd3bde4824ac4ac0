"""Reward-model trainer throughput against a bare torch loop, in one process.

Both sides train the same RM (352-512-512-512-128-32-1, Tanh) from the same initial weights
with Adam 1e-3, StepLR(1000, 0.5) and batches of ``--batch`` window pairs drawn with
replacement. The bare loop indexes window tensors that are already materialised in memory;
the trainer (:class:`RewardModelTrainer`, default config but ``max_steps``) gathers windows
from its frame store each step and does everything it does in production (the final
validation pass, progress callbacks, early-stopping bookkeeping), all inside its timing.

The two are interleaved every ``--segment`` steps through the trainer's progress callback,
so load from other processes on this shared CPU hits both alike; each rate is steps / total
time of that side.

Goal: ratio (trainer / bare steps per second) >= 0.9. Last line: one JSON object.

    .venv/bin/python bench/rm_train.py [--steps 60] [--segment 5] [--rounds 2] [--batch 4096] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

from worker.training.rm.model import RewardModel
from worker.training.rm.synthetic import jerk_labels
from worker.training.rm.trainer import RewardModelTrainer, RMTrainConfig, init_model, prepare_data


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


class BareLoop:
    """The plain loop over in-memory windows w1, w2 [N, 352]: sample, forward, BT loss, Adam, StepLR."""

    def __init__(self, model: RewardModel, w1: torch.Tensor, w2: torch.Tensor, batch: int) -> None:
        self.model, self.w1, self.w2, self.batch = model, w1, w2, batch
        self.opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        self.sched = torch.optim.lr_scheduler.StepLR(self.opt, step_size=1000, gamma=0.5)
        self.gen = torch.Generator(device=w1.device).manual_seed(0)

    def run(self, steps: int) -> None:
        b, n = self.batch, self.w1.shape[0]
        for _ in range(steps):
            idx = torch.randint(n, (b,), generator=self.gen, device=self.w1.device)
            r = self.model(torch.cat([self.w1[idx], self.w2[idx]]))
            loss = -F.logsigmoid(r[:b] - r[b:]).mean()
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.sched.step()
        _sync(self.w1.device)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="trainer steps per round")
    ap.add_argument("--segment", type=int, default=5, help="steps per interleaved segment")
    ap.add_argument("--rounds", type=int, default=2, help="trainer runs (each from the same init)")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--pairs", type=int, default=300, help="synthetic labelled pairs (two hands)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu", help="torch device for both sides, e.g. cuda")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    labels = jerk_labels(np.random.default_rng(0), args.pairs, lengths=(40, 200), n_hands=2)
    cfg = dataclasses.replace(
        RMTrainConfig(),
        batch_size=args.batch,
        max_steps=args.steps,
        device=args.device,
        progress_every=args.segment,
    )
    data = prepare_data(labels, cfg)
    w1_np, w2_np = data.train.windows()
    w1, w2 = torch.from_numpy(w1_np).to(args.device), torch.from_numpy(w2_np).to(args.device)
    init = init_model(cfg).state_dict()
    print(
        f"{data.train.num_windows} train / {data.val.num_windows if data.val else 0} val windows, "
        f"batch {args.batch}, {args.rounds} x {args.steps} trainer steps interleaved with bare steps "
        f"every {args.segment}, torch threads {args.threads}",
        file=sys.stderr,
    )

    # Interleave at a fine grain: the trainer's progress callback (every --segment steps) closes
    # a trainer segment, runs --segment bare steps, and reopens the clock. Load from other
    # processes then hits both sides alike; each side's rate is total steps / its total time.
    bare_model = RewardModel().to(args.device)
    bare_model.load_state_dict(init)
    bare = BareLoop(bare_model, w1, w2, args.batch)
    bare.run(3)  # allocator and kernels warm up
    trainer_time = 0.0
    bare_time = 0.0
    bare_steps = 0
    mark = 0.0

    def interleave(cur: int, total: int) -> None:
        nonlocal trainer_time, bare_time, bare_steps, mark
        trainer_time += time.perf_counter() - mark
        t0 = time.perf_counter()
        bare.run(args.segment)
        bare_time += time.perf_counter() - t0
        bare_steps += args.segment
        mark = time.perf_counter()

    for _ in range(args.rounds):
        trainer = RewardModelTrainer(data.train, data.val, cfg, init_model(cfg))
        mark = time.perf_counter()
        result = trainer.train(progress=interleave)  # the last call closes the final segment
        assert result.metrics["steps"] == args.steps

    value = args.rounds * args.steps / trainer_time
    baseline = bare_steps / bare_time
    ratio = value / baseline
    print(f"trainer {value:.3f} steps/s vs bare loop {baseline:.3f} steps/s: ratio {ratio:.3f} (goal >= 0.9)")
    print(
        json.dumps(
            {
                "metric": "rm_train_steps_per_s",
                "value": round(value, 4),
                "baseline": round(baseline, 4),
                "ratio": round(ratio, 4),
                "unit": "steps/s",
            }
        )
    )


if __name__ == "__main__":
    main()
