"""``--teacher`` specs, and the CLI's one-line error for a bad one."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from dexprefs.teachers import SpecError, Teacher, parse_teacher_spec, parse_teacher_specs


def test_the_documented_example():
    spec = parse_teacher_spec("name=t1,criterion=jerk,noise=stochastic,beta=5,threshold=0.1,seed=0")
    assert spec.name == "t1"
    assert spec.teacher == Teacher(criterion="jerk", beta=5.0, threshold=0.1, seed=0)
    assert spec.teacher.noise_models == ("stochastic", "equal")


def test_presets_fill_defaults_and_explicit_values_win():
    assert parse_teacher_spec("name=a").teacher == Teacher()
    assert parse_teacher_spec("name=a,noise=stochastic").teacher.beta == 1.0
    assert parse_teacher_spec("name=a,noise=mistake+myopic").teacher == Teacher(eps=0.1, gamma=0.9)
    assert parse_teacher_spec("name=a,noise=equal,threshold=0.3").teacher.threshold == 0.3
    assert parse_teacher_spec("name=a,noise=stochastic,beta=inf").teacher.beta is None
    skip = parse_teacher_spec("name=a,noise=skip,skip_threshold=-0.5,criterion=action_magnitude").teacher
    assert skip.skip_threshold == -0.5 and skip.criterion == "action_magnitude"
    absolute = parse_teacher_spec("name=a,threshold=0.01,threshold_scale=absolute").teacher
    assert absolute.threshold_scale == "absolute"
    assert parse_teacher_spec("name=a,criterion=dexprefs.teachers.criteria:jerk").teacher.criterion == (
        "dexprefs.teachers.criteria:jerk"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("criterion=jerk", "name= .* is required"),
        ("name=a,colour=red", "unknown key 'colour'"),
        ("name=a,beta=lots", "beta='lots' is not a number"),
        ("name=a,noise=loud", "unknown noise 'loud'"),
        ("name=a,noise=skip", "needs skip_threshold"),
        ("name=a,criterion=smoothness", "unknown criterion 'smoothness'"),
        ("name=a,eps=2", "eps must be in"),
        ("name=a,,eps=0.1", "empty item"),
        ("name=a,eps", "is not key=value"),
        ("name=a,eps=0.1,eps=0.2", "given twice"),
        ("name=bad name", "may use only"),
        ("name=a,seed=1.5", "not an integer"),
    ],
)
def test_bad_specs_name_the_problem(text, message):
    with pytest.raises(SpecError, match=message):
        parse_teacher_spec(text)


def test_two_specs_may_not_share_a_name():
    with pytest.raises(SpecError, match="used by two"):
        parse_teacher_specs(["name=a", "name=a,eps=0.1"])


def test_cli_bad_spec_is_one_line_and_exit_code_2(monkeypatch):
    from dexprefs.cli import app

    monkeypatch.setenv("DEXPREFS_TEACHER_PASSWORD", "password-123")
    result = CliRunner().invoke(app, ["teach", "--teacher", "name=t1", "--teacher", "name=t2,noise=loud"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "unknown noise 'loud'" in lines[0]
