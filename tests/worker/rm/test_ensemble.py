import dataclasses

import numpy as np
import pytest
import torch

from worker.training.rm.ensemble import RewardEnsemble, disagreement, preference_probabilities, train_ensemble
from worker.training.rm.model import RewardModel
from worker.training.rm.synthetic import jerk_labels, smooth_trajectory
from worker.training.rm.trainer import RMTrainConfig

CFG = RMTrainConfig(batch_size=64, max_steps=20, eval_every=10, val_fraction=0.25, progress_every=10)


def test_members_train_on_different_bootstrap_samples() -> None:
    labels = jerk_labels(np.random.default_rng(11), 30, lengths=(20, 40))
    calls: list[tuple[int, int]] = []
    res = train_ensemble(labels, k=3, config=CFG, progress=lambda c, t: calls.append((c, t)))
    assert len(res.ensemble) == 3 and res.metrics["members"] == 3
    assert calls[-1] == (60, 60) and [c for c, _ in calls] == sorted(c for c, _ in calls)
    samples = [m.data_summary["train_pairs"] for m in res.members]
    assert all(s == samples[0] for s in samples)  # bootstrap keeps the number of labels
    w = [m.model.state_dict()["net.0.weight"] for m in res.members]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[1], w[2])
    assert res.members[0].val_pair_ids == res.members[2].val_pair_ids  # one shared validation split
    x = torch.randn(5, 352)
    with torch.no_grad():
        torch.testing.assert_close(res.ensemble(x), torch.stack([m.model(x) for m in res.members]).mean(0))


def test_disagreement_is_std_of_member_preference_probabilities() -> None:
    rng = np.random.default_rng(5)
    torch.manual_seed(0)
    members = [RewardModel().eval() for _ in range(4)]
    ens = RewardEnsemble(members)
    cands = [(smooth_trajectory(rng, 20, 2, 0.05), smooth_trajectory(rng, 15, 2, 0.3)) for _ in range(3)]
    cands.append((smooth_trajectory(rng, 5, 2), smooth_trajectory(rng, 30, 2)))  # shorter than M
    probs = preference_probabilities(ens, cands)
    assert probs.shape == (4, 4)
    # by hand for member 2, candidate 1: sigmoid of the mean window score difference
    from worker.training.rm.windows import PreferencePair, pair_windows

    w1, w2 = pair_windows(PreferencePair(0, *cands[1]))
    with torch.no_grad():
        d = members[2](torch.from_numpy(w1)) - members[2](torch.from_numpy(w2))
    assert probs[2, 1] == pytest.approx(torch.sigmoid(d.double().mean()).item(), abs=1e-6)
    np.testing.assert_allclose(probs[:, 3], 0.5)
    dis = disagreement(ens, cands)
    np.testing.assert_allclose(dis, probs.std(axis=0), atol=1e-12)
    assert dis[3] == 0.0 and (dis[:3] > 0).all()
    single = preference_probabilities(members[2], cands)
    np.testing.assert_allclose(single[0], probs[2], atol=1e-6)


def test_warm_start_each_member_from_parents() -> None:
    labels = jerk_labels(np.random.default_rng(12), 20, lengths=(20, 30))
    parents = [RewardModel() for _ in range(2)]
    res = train_ensemble(labels, k=2, config=dataclasses.replace(CFG, max_steps=0), parents=parents)
    for p, m in zip(parents, res.members, strict=True):
        torch.testing.assert_close(m.model.state_dict()["net.0.weight"], p.state_dict()["net.0.weight"])
    with pytest.raises(ValueError, match="parents"):
        train_ensemble(labels, k=3, config=CFG, parents=parents)
