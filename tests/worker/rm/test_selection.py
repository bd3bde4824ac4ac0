"""Pair selection for train batches: scores from an RM ensemble and the choice of pairs."""

import numpy as np
import pytest
import torch

from worker.training.rm.ensemble import RewardEnsemble, preference_probabilities
from worker.training.rm.model import RewardModel
from worker.training.rm.selection import candidate_probabilities, choose, selection_scores
from worker.training.rm.synthetic import smooth_trajectory


def _ensemble(k: int = 4) -> RewardEnsemble:
    torch.manual_seed(0)
    return RewardEnsemble([RewardModel().eval() for _ in range(k)])


def test_candidate_probabilities_equal_the_pairwise_windows_computation() -> None:
    rng = np.random.default_rng(3)
    trajectories = [smooth_trajectory(rng, h, 2, 0.1) for h in (20, 15, 30, 5, 12)]
    pairs = [(0, 1), (1, 2), (2, 0), (3, 1), (4, 2), (0, 4)]
    ens = _ensemble()
    fast = candidate_probabilities(ens, trajectories, pairs)
    slow = preference_probabilities(ens, [(trajectories[a], trajectories[b]) for a, b in pairs])
    assert fast.shape == (4, len(pairs))
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    np.testing.assert_allclose(fast[:, 3], 0.5)  # trajectory 3 is shorter than the window
    single = candidate_probabilities(ens.members[1], trajectories, pairs)
    np.testing.assert_allclose(single[0], fast[1], atol=1e-6)


def test_the_selection_ranks_a_pair_the_ensemble_disagrees_on_above_one_it_agrees_on() -> None:
    rng = np.random.default_rng(4)
    same = smooth_trajectory(rng, 25, 2, 0.1)
    other = smooth_trajectory(rng, 25, 2, 0.6)
    trajectories = [same, same, other]
    pairs = [(0, 1), (0, 2)]  # identical clips: every member says 0.5; different ones: members differ
    probabilities = candidate_probabilities(_ensemble(), trajectories, pairs)
    scores = selection_scores(probabilities, "disagreement")
    assert scores[0] == pytest.approx(0.0, abs=1e-12) and scores[1] > 1e-4
    picked = choose(["HandOver", "HandOver"], scores, 1, uniform_share=0.0, seed=0)
    assert picked == [(1, False)]
    # Entropy asks about the pair the RM cannot tell apart: 1 bit for the identical clips.
    entropy = selection_scores(probabilities, "entropy")
    assert entropy[0] == pytest.approx(1.0) and entropy[1] < 1.0
    assert choose(["HandOver", "HandOver"], entropy, 1, uniform_share=0.0, seed=0) == [(0, False)]


def test_choose_spreads_over_tasks_keeps_the_uniform_share_and_takes_top_scores() -> None:
    groups = ["A"] * 10 + ["B"] * 10 + ["C"] * 2
    scores = np.arange(22, dtype=float)  # later candidates score higher
    picked = choose(groups, scores, 12, uniform_share=0.5, seed=1)
    indices = [i for i, _ in picked]
    assert len(indices) == len(set(indices)) == 12
    by_group = {g: [i for i in indices if groups[i] == g] for g in "ABC"}
    assert {g: len(v) for g, v in by_group.items()} == {"A": 5, "B": 5, "C": 2}
    assert [groups[i] for i in indices[:3]] == ["A", "B", "C"]  # interleaved like a uniform batch
    for group, quota in (("A", 5), ("B", 5)):
        drawn = [i for i, uniform in picked if uniform and groups[i] == group]
        selected = [i for i, uniform in picked if not uniform and groups[i] == group]
        assert len(drawn) == round(0.5 * quota) == 2 and len(selected) == 3
        left = sorted((i for i in range(22) if groups[i] == group and i not in drawn), reverse=True)
        assert sorted(selected, reverse=True) == left[:3]  # the top scores of what was not drawn
    assert len(choose(groups, scores, 100, uniform_share=0.2, seed=1)) == 22
    with pytest.raises(ValueError, match="uniform_share"):
        choose(groups, scores, 3, uniform_share=1.5, seed=0)
    with pytest.raises(ValueError, match="pair selection"):
        selection_scores(np.zeros((2, 3)), "largest")  # type: ignore[arg-type]
