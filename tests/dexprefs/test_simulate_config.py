"""``dexprefs simulate``'s config: its errors (one readable line), the arms and pretrained
originals it checks when it loads, and the iteration bodies it sends."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from dexprefs.simulate import SimulationConfig, SimulationError


def test_config_errors_are_one_readable_line(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SimulationError, match="is not valid JSON"):
        SimulationConfig.load(bad)
    bad.write_text(json.dumps({"iteration": {}, "teachrs": []}))
    with pytest.raises(SimulationError, match="unknown key\\(s\\) teachrs"):
        SimulationConfig.load(bad)
    bad.write_text(json.dumps({"teachers": ["name=t"]}))
    with pytest.raises(SimulationError, match="'iteration'"):
        SimulationConfig.load(bad)
    good = tmp_path / "good.toml"
    good.write_text(
        'iterations = 3\nteachers = ["name=t1,criterion=jerk"]\n[iteration]\ntasks = ["HandOver"]\n'
    )
    config = SimulationConfig.load(good)
    assert (
        config.iterations == 3
        and config.iteration == {"tasks": ["HandOver"]}
        and config.teachers == ["name=t1,criterion=jerk"]
    )


def test_cli_refuses_a_bad_teacher_spec_with_exit_code_2(tmp_path) -> None:
    from dexprefs.cli import app

    config = tmp_path / "sim.json"
    config.write_text(json.dumps({"iteration": {"tasks": ["HandOver"]}, "teachers": ["criterion=jerk"]}))
    result = CliRunner().invoke(app, ["simulate", "--config", str(config), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "error:" in result.output and len(result.output.strip().splitlines()) == 1
    config.write_text(json.dumps({"iteration": {"tasks": ["HandOver"]}, "teachers": []}))
    result = CliRunner().invoke(app, ["simulate", "--config", str(config)])
    assert result.exit_code == 2 and "at least one teacher" in result.output


def test_arms_are_checked_when_the_config_loads(tmp_path) -> None:
    path = tmp_path / "arms.json"
    base = {"iteration": {"tasks": ["HandOver"]}, "teachers": ["name=t,criterion=jerk"]}

    def load(arms: object) -> SimulationConfig:
        path.write_text(json.dumps(base | {"arms": arms}))
        return SimulationConfig.load(path)

    with pytest.raises(SimulationError, match=r"arms\[0\]: unknown key\(s\) finetune_ppo"):
        load([{"name": "task-only", "finetune": {"variant": "task"}, "finetune_ppo": {"env_steps": 9}}])
    with pytest.raises(SimulationError, match=r"arms\[0\].name: 1-40 lowercase"):
        load([{"name": "Task Only", "finetune": {"variant": "task"}}])
    with pytest.raises(SimulationError, match=r"arms\[1\].name: 'a' is already an arm"):
        load([{"name": "a", "finetune": {"variant": "task"}}, {"name": "a", "finetune": {"variant": "task"}}])
    with pytest.raises(SimulationError, match=r"arms\[0\].finetune: an object with at least the variant"):
        load([{"name": "a", "finetune": {"alpha": 0.1}}])
    with pytest.raises(SimulationError, match=r"arms\[0\]: .*variant"):
        load([{"name": "a", "finetune": {"variant": "handcrafted"}}])
    with pytest.raises(SimulationError, match="'arms' must be a list"):
        load({"name": "a"})
    config = load([{"name": "task-only", "finetune": {"variant": "task"}}])
    assert [(arm.name, arm.finetune) for arm in config.arms] == [("task-only", {"variant": "task"})]


def test_pretrained_originals_are_checked_when_the_config_loads_and_copied_into_the_store_once(
    tmp_path,
) -> None:
    from dexprefs.simulate_cli import _store_pretrained
    from server.config import Settings

    checkpoint = tmp_path / "run" / "checkpoints" / "iter_000600"
    checkpoint.mkdir(parents=True)
    for name, text in (
        ("model.safetensors", "w"),
        ("config.json", '{"task": "HandOver"}'),
        ("state.json", "{}"),
    ):
        (checkpoint / name).write_text(text)
    path = tmp_path / "sim.json"
    base = {"iteration": {"tasks": ["HandOver"]}, "teachers": ["name=t,criterion=jerk"]}

    def load(pretrained: object, iteration: dict | None = None) -> SimulationConfig:
        path.write_text(
            json.dumps(base | {"pretrained": pretrained} | ({"iteration": iteration} if iteration else {}))
        )
        return SimulationConfig.load(path)

    with pytest.raises(SimulationError, match=r"pretrained.Pen: not one of iteration.tasks"):
        load({"Pen": "run/checkpoints/iter_000600"})
    with pytest.raises(
        SimulationError, match=r"pretrained.HandOver: .*/checkpoints is neither .* \(no model"
    ):
        load({"HandOver": "run/checkpoints"})
    (tmp_path / "run" / "checkpoints" / "iter_000900").mkdir()  # a checkpoint still being written
    assert load({"HandOver": "run"}).pretrained == {"HandOver": checkpoint.resolve()}  # a run: its last
    with pytest.raises(SimulationError, match="pretrained and iteration.originals_from exclude each other"):
        load(
            {"HandOver": "run/checkpoints/iter_000600"},
            {"tasks": ["HandOver"], "originals_from": {"HandOver": "x"}},
        )
    with pytest.raises(SimulationError, match="'pretrained' maps a task"):
        load(["run"])
    config = load({"HandOver": "run/checkpoints/iter_000600"})  # relative to the config's folder
    assert config.pretrained == {"HandOver": checkpoint.resolve()}

    settings = Settings(data_dir=tmp_path / "data")
    first = _store_pretrained(config.pretrained, settings)
    assert list(first) == ["HandOver"] and first["HandOver"].startswith("pretrained/HandOver-")
    copied = settings.artifacts_dir / first["HandOver"]
    assert (copied / "config.json").read_text() == '{"task": "HandOver"}'
    assert _store_pretrained(config.pretrained, settings) == first  # a resumed run reuses the copy
    (checkpoint / "model.safetensors").write_text("other weights")
    assert _store_pretrained(config.pretrained, settings) != first  # other weights, another copy


def test_only_the_first_iteration_starts_from_the_pretrained_checkpoints(tmp_path) -> None:
    from dexprefs.simulate import Simulation
    from dexprefs.simulate.config import Arm

    iteration = {"tasks": ["HandOver"], "originals_from": {"HandOver": "pretrained/HandOver-abc"}}
    config = SimulationConfig(iteration=iteration, teachers=[])
    sim = Simulation(api=None, base_url="", config=config, teachers=[], teacher_password="", out_dir=tmp_path)  # type: ignore[arg-type]
    assert sim.iteration_body(None) == iteration | {"from_scratch": True}
    later = sim.iteration_body(1)
    assert later == {"tasks": ["HandOver"], "parent_id": 1}
    arm = sim.iteration_body(3, Arm("task-only", {"variant": "task"}), reward_model_id=7)
    assert arm == {
        "tasks": ["HandOver"], "parent_id": 3, "finetune": {"variant": "task"}, "train_rm": False,
        "reward_model_id": 7,
    }  # fmt: skip
    assert config.iteration == iteration  # the config itself is left as it was
