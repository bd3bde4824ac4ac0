"""PPO-free search (`scripts/cem_search.py`): CEM raises the return of a catch task and finds catches."""

from __future__ import annotations

import numpy as np
import pytest

from scripts.cem_search import CEMConfig, action_groups, cem_search, plan_actions


def test_plan_actions_shapes_and_groups() -> None:
    groups = action_groups(52, 2)
    assert len(groups) == 2 * (5 + 2 + 1)
    assert sorted(np.concatenate(groups).tolist()) == [c for c in range(52) if c % 26 != 5]  # yaw left at 0
    theta = np.zeros((3, len(groups) * 4))
    theta[1, :] = 10.0
    a = plan_actions(theta, groups, 52, 75)
    assert a.shape == (75, 3, 52)
    assert np.all(a[:, 0] == 0.0) and np.allclose(a[:, 1, groups[0]], np.tanh(10.0))
    assert np.all(a[:, :, 5] == 0.0)


@pytest.mark.slow
def test_cem_raises_catch_underarm_return() -> None:
    result = cem_search("CatchUnderarm", CEMConfig(iterations=6, population=32, seed=0))
    assert len(result.mean_return) == 6
    assert result.mean_return[-1] > 1.4 * result.mean_return[0], result.mean_return
    assert max(result.best_return) > 2.0 * result.mean_return[0]
    assert result.plan is not None and result.plan.shape == (75, 52)
