"""The device a PPO or RM config names: a CUDA device this worker cannot use is a one-line error
before any environment is built, and a checkpoint trained on CUDA resumes on the CPU."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from worker.training.devices import DeviceUnavailable, torch_device
from worker.training.ppo.checkpoints import latest_checkpoint, load_checkpoint
from worker.training.ppo.config import PPOConfig
from worker.training.ppo.trainer import train_policy
from worker.training.rm.config import RMTrainConfig
from worker.training.rm.trainer import init_model

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="this host has a CUDA device")
CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def _tiny(**kw: object) -> PPOConfig:
    base: dict[str, object] = {
        "task": "toy", "num_envs": 16, "rollout_steps": 16, "actor_hidden": (32, 32), "critic_hidden": (32, 32),
        "total_iterations": 4, "checkpoint_every": 2, "eval_episodes": 0, "seed": 0,
    }  # fmt: skip
    return PPOConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_the_cpu_is_always_a_device() -> None:
    assert torch_device("cpu") == torch.device("cpu")


@NO_CUDA
@pytest.mark.parametrize("name", ["cuda", "cuda:1"])
def test_a_cuda_device_on_a_host_without_one_is_a_readable_error(name: str) -> None:
    with pytest.raises(DeviceUnavailable) as caught:
        torch_device(name)
    message = str(caught.value)
    assert f"device {name!r} asked for" in message and "no CUDA device" in message
    assert "--queues gpu" in message and "\n" not in message


@NO_CUDA
def test_ppo_on_cuda_without_one_fails_before_building_an_environment(tmp_path: Path, toy_factory) -> None:
    built: list[str] = []

    def factory(task: str, num_envs: int, seed: int):  # type: ignore[no-untyped-def]
        built.append(task)
        return toy_factory(task, num_envs, seed)

    with pytest.raises(DeviceUnavailable, match="no CUDA device"):
        train_policy(_tiny(device="cuda"), tmp_path, env_factory=factory)
    assert built == [] and latest_checkpoint(tmp_path) is None


@NO_CUDA
def test_an_rm_on_cuda_without_one_fails_with_the_same_error() -> None:
    with pytest.raises(DeviceUnavailable, match="'cuda' asked for"):
        init_model(RMTrainConfig(device="cuda"))


@CUDA
def test_a_checkpoint_trained_on_cuda_resumes_on_the_cpu(tmp_path: Path, toy_factory) -> None:
    train_policy(_tiny(device="cuda", total_iterations=2), tmp_path, env_factory=toy_factory)
    saved = load_checkpoint(latest_checkpoint(tmp_path))  # type: ignore[arg-type]
    moments = saved.optim["optimizer"]["state"]
    assert moments and all(t.device.type == "cpu" for m in moments.values() for t in m.values())
    result = train_policy(_tiny(device="cpu"), tmp_path, env_factory=toy_factory)
    assert result.iteration == 4
    weights = load_checkpoint(latest_checkpoint(tmp_path)).agent.state_dict()  # type: ignore[arg-type]
    assert all(np.isfinite(w.numpy()).all() for w in weights.values())


@pytest.mark.slow
def test_ppo_trains_on_envs_stepped_by_mujoco_warp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``sim_backend="warp"``: the trainer's envs and its checkpoint evaluations are Warp-stepped."""
    import sim

    made: list[tuple[str, str | None]] = []
    real_make = sim.make

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        env = real_make(*args, **kwargs)
        made.append((env.backend, kwargs.get("device")))
        return env

    monkeypatch.setattr(sim, "make", spy)
    config = PPOConfig(
        task="HandOver", num_envs=4, rollout_steps=4, total_iterations=2, checkpoint_every=2,
        eval_episodes=2, actor_hidden=(32,), critic_hidden=(32,), seed=0, sim_backend="warp", sim_device="cpu",
    )  # fmt: skip
    result = train_policy(config, tmp_path)
    assert made == [("warp", "cpu"), ("warp", "cpu")]  # training, then the checkpoint's evaluation
    assert [row["global_step"] for row in result.metrics] == [16, 32]
    assert all(np.isfinite(row["task_reward"]) for row in result.metrics)
    assert load_checkpoint(latest_checkpoint(tmp_path)).config.sim_backend == "warp"  # type: ignore[arg-type]


@NO_CUDA
def test_ppo_on_a_cuda_warp_device_without_one_is_a_readable_error(tmp_path: Path) -> None:
    from sim.warp_physics import WarpUnavailable

    config = _tiny(task="HandOver", num_envs=2, sim_backend="warp", sim_device="cuda")
    with pytest.raises(WarpUnavailable, match="Warp device 'cuda' is not available"):
        train_policy(config, tmp_path)
    assert latest_checkpoint(tmp_path) is None
