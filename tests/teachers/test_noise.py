"""The B-Pref noise models' statistics, and left/right relative to what was shown."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest

from dexprefs.teachers import Teacher

DRAWS = 20_000


def answers(teacher: Teacher, left: float, right: float, n: int = DRAWS) -> Counter[str]:
    rng = teacher.rng()
    return Counter(teacher.decide(left, right, rng) for _ in range(n))


def test_oracle_always_picks_the_better_side_and_ties_are_not_sure():
    oracle = Teacher()
    rng = np.random.default_rng(0)
    for left, right in rng.normal(size=(500, 2)):
        assert oracle.decide(left, right, oracle.rng()) == ("left" if left > right else "right")
    assert oracle.decide(-0.3, -0.3, oracle.rng()) == "not_sure"
    assert oracle.noise_models == ("oracle",) and Teacher(beta=math.inf).beta is None


def test_stochastic_follows_the_softmax_of_beta_times_the_scores():
    for beta, left, right in ((2.0, 0.0, 0.5), (10.0, -0.31, -0.35), (0.0, -5.0, 3.0)):
        teacher = Teacher(beta=beta, seed=7)
        counts = answers(teacher, left, right)
        expected = math.exp(beta * right) / (math.exp(beta * left) + math.exp(beta * right))
        assert counts["right"] / DRAWS == pytest.approx(expected, abs=0.015)
        assert counts["not_sure"] == 0


def test_mistake_flips_at_rate_eps():
    counts = answers(Teacher(eps=0.2, seed=3), left=1.0, right=0.0)
    assert counts["right"] / DRAWS == pytest.approx(0.2, abs=0.012)
    # Combined with stochastic: P(right) = p (1 - eps) + (1 - p) eps.
    p = 1 / (1 + math.exp(-1.0))
    counts = answers(Teacher(beta=1.0, eps=0.1, seed=4), left=0.0, right=1.0)
    assert counts["right"] / DRAWS == pytest.approx(p * 0.9 + (1 - p) * 0.1, abs=0.015)


def test_equal_is_not_sure_under_the_relative_threshold():
    teacher = Teacher(threshold=0.1)  # relative: less than 10 % of the mean magnitude apart
    rng = teacher.rng()
    assert teacher.decide(-1.00, -1.05, rng) == "not_sure"  # gap 0.05 < 0.1 * 1.025
    assert teacher.decide(-1.00, -1.20, rng) == "left"
    assert teacher.decide(0.0010, 0.0015, rng) == "right"  # tiny scores, 40 % apart: decisive
    assert teacher.decide(100.0, 105.0, rng) == "not_sure"
    # Under the threshold it is never a coin flip, even with stochastic and mistake noise on.
    assert answers(Teacher(threshold=0.1, beta=1.0, eps=0.3), -1.0, -1.02, 2000) == {"not_sure": 2000}


def test_equal_with_an_absolute_threshold_uses_criterion_units():
    teacher = Teacher(threshold=0.1, threshold_scale="absolute")
    rng = teacher.rng()
    assert teacher.decide(0.0010, 0.0015, rng) == "not_sure"
    assert teacher.decide(100.0, 100.05, rng) == "not_sure"
    assert teacher.decide(100.0, 100.2, rng) == "right"


def test_myopic_with_a_small_gamma_looks_only_at_the_end():
    early = np.array([0.0] * 9 + [-1.0])  # good all along, bad at the end
    late = np.array([-1.0] * 9 + [0.0])  # bad all along, good at the end
    full, myopic = Teacher(), Teacher(gamma=0.1)
    assert full.score_rewards(early) > full.score_rewards(late)
    assert myopic.score_rewards(early) < myopic.score_rewards(late)
    assert full.score_rewards(early) == pytest.approx(-0.1)
    weights = myopic.weights(10)
    assert weights.sum() == pytest.approx(1.0) and weights[-1] == pytest.approx(0.9, abs=1e-9)
    assert Teacher(gamma=0.0).weights(5).tolist() == [0, 0, 0, 0, 1]
    # Normalised: a longer constant trajectory scores the same as a shorter one.
    assert myopic.score_rewards(np.full(50, -0.4)) == pytest.approx(myopic.score_rewards(np.full(5, -0.4)))


def test_skip_when_both_scores_are_below_the_skip_threshold():
    teacher = Teacher(skip_threshold=-0.5)
    rng = teacher.rng()
    assert teacher.decide(-0.9, -0.6, rng) == "skip"
    assert teacher.decide(-0.9, -0.4, rng) == "right"
    assert teacher.decide(-0.4, -0.9, rng) == "left"


def test_the_answer_is_relative_to_the_side_shown():
    smooth = {"joint_pos": np.zeros((12, 2, 24)), "actions": np.zeros((12, 2, 20))}
    shaky = {
        "joint_pos": np.random.default_rng(0).uniform(-0.5, 0.5, (12, 2, 24)),
        "actions": np.zeros((12, 2, 20)),
    }
    oracle = Teacher(criterion="jerk")
    assert oracle.answer(shaky, smooth, oracle.rng()) == "right"
    assert oracle.answer(smooth, shaky, oracle.rng()) == "left"
    assert oracle.score(smooth) == 0.0 > oracle.score(shaky)


def test_seeded_draws_repeat_and_profiles_round_trip():
    teacher = Teacher(criterion="finger_spread", beta=3.0, eps=0.05, threshold=0.02, gamma=0.95, seed=11)
    assert answers(teacher, 0.1, 0.2, 200) == answers(teacher, 0.1, 0.2, 200)
    first = [teacher.decide(0.1, 0.2, teacher.rng()) for _ in range(3)]
    assert len(set(first)) == 1  # a fresh generator per call: the same first draw
    profile = teacher.to_profile()
    assert json.loads(json.dumps(profile, allow_nan=False)) == profile
    assert profile["noise"] == "stochastic+mistake+equal+myopic" and profile["seed"] == 11
    assert Teacher.from_profile({"teacher": profile}) == teacher
    assert Teacher().to_profile()["beta"] is None


@pytest.mark.parametrize(
    "bad",
    [
        {"eps": 1.5},
        {"beta": -1.0},
        {"gamma": 1.2},
        {"threshold": -0.1},
        {"threshold_scale": "log"},
        {"seed": -1},
    ],
)
def test_parameters_are_validated(bad):
    with pytest.raises(ValueError):
        Teacher(**bad)
