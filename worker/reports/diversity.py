"""Diversity of a policy set (seed, "Quantitative Comparison" and t-SNE figure).

Diversity is the mean pairwise Euclidean distance between trajectories of DIFFERENT policies,
computed on the joint positions of both hands only (`joint_pos [H, n_hands, 24]`, scaled to [-1, 1]
by sim), as in the paper: velocities or forces would dominate by magnitude.

Length alignment: trajectories end at reset, so lengths differ (20-600 steps). Each trajectory is
resampled to a fixed `length` L (default 100) by linear interpolation over normalised time
t = k / (H - 1) in [0, 1]; the distance of two trajectories is the Euclidean norm of the difference
of the resampled `[L, n_hands * 24]` arrays, i.e. sqrt(sum_k ||x_k - y_k||^2). Resampling compares
the motions phase by phase over their whole duration (truncating to the shorter one would drop the
end of the longer motion). The value grows with sqrt(L); `rms_step_distance` = distance / sqrt(L)
is the length-free version, both are reported.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ALIGN_LENGTH = 100


def load_joint_pos(paths: Sequence[str | Path]) -> list[np.ndarray]:
    """`joint_pos [H, n_hands, 24]` of each trajectory `.npz`."""
    out = []
    for p in paths:
        with np.load(p) as f:
            out.append(np.asarray(f["joint_pos"], dtype=np.float64))
    return out


def flatten_hands(joint_pos: np.ndarray) -> np.ndarray:
    """`[H, n_hands, 24]` (or already `[H, D]`) -> `[H, n_hands * 24]`."""
    x = np.asarray(joint_pos, dtype=np.float64)
    return x.reshape(x.shape[0], -1)


def align_length(x: np.ndarray, length: int = ALIGN_LENGTH) -> np.ndarray:
    """Resample `[H, D]` to `[length, D]` by linear interpolation over normalised time."""
    x = np.asarray(x, dtype=np.float64)
    H = x.shape[0]
    if H == 0:
        raise ValueError("empty trajectory")
    if H == 1:
        return np.repeat(x, length, axis=0)
    src = np.linspace(0.0, 1.0, H)
    dst = np.linspace(0.0, 1.0, length)
    return np.stack([np.interp(dst, src, x[:, d]) for d in range(x.shape[1])], axis=1)


def trajectory_distance(a: np.ndarray, b: np.ndarray, length: int = ALIGN_LENGTH) -> float:
    """Euclidean distance of two trajectories' joint positions after alignment to `length` steps."""
    xa, xb = align_length(flatten_hands(a), length), align_length(flatten_hands(b), length)
    if xa.shape != xb.shape:
        raise ValueError(f"trajectories have different widths: {xa.shape} vs {xb.shape}")
    return float(np.linalg.norm(xa - xb))


def mean_pairwise_distance(
    trajectories: Sequence[np.ndarray], policy_ids: Sequence[Hashable], length: int = ALIGN_LENGTH
) -> tuple[float, int]:
    """Mean distance over all pairs (i < j) with different policies; returns (mean, number of pairs).

    NaN when fewer than two policies are present.
    """
    if len(trajectories) != len(policy_ids):
        raise ValueError("one policy id per trajectory")
    aligned = [align_length(flatten_hands(t), length) for t in trajectories]
    dists = [
        float(np.linalg.norm(aligned[i] - aligned[j]))
        for i in range(len(aligned))
        for j in range(i + 1, len(aligned))
        if policy_ids[i] != policy_ids[j]
    ]
    return (float(np.mean(dists)) if dists else float("nan")), len(dists)


def tsne_embedding(
    trajectories: Sequence[np.ndarray],
    policy_ids: Sequence[Hashable],
    max_points: int = 3000,
    perplexity: float = 30.0,
    seed: int = 0,
) -> tuple[np.ndarray, list[Hashable]]:
    """t-SNE (scikit-learn) of the per-step joint positions of both hands; `[P, 2]` and the policy of
    each point. States are subsampled uniformly (seeded) to at most `max_points`."""
    from sklearn.manifold import TSNE

    states = np.concatenate([flatten_hands(t) for t in trajectories])
    labels = [pid for t, pid in zip(trajectories, policy_ids, strict=True) for _ in range(len(t))]
    rng = np.random.default_rng(seed)
    if len(states) > max_points:
        keep = np.sort(rng.choice(len(states), max_points, replace=False))
        states, labels = states[keep], [labels[i] for i in keep]
    perplexity = min(perplexity, max(1.0, (len(states) - 1) / 3.0))
    emb = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(states)
    return np.asarray(emb), labels


def plot_tsne(
    embedding: np.ndarray, labels: Sequence[Hashable], png_path: str | Path, title: str = ""
) -> Path:
    """Scatter of the embedding coloured by policy, written as PNG (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 5), dpi=120)
    unique = list(dict.fromkeys(labels))
    cmap = plt.get_cmap("tab10" if len(unique) <= 10 else "tab20")
    lab = np.array([unique.index(x) for x in labels])
    for k, pid in enumerate(unique):
        m = lab == k
        ax.scatter(embedding[m, 0], embedding[m, 1], s=4, color=cmap(k % cmap.N), label=str(pid))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or "t-SNE of hand joint positions")
    ax.legend(markerscale=3, fontsize=7, title="policy", loc="best")
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)
    return png_path


def diversity_report(
    trajectories: Sequence[np.ndarray],
    policy_ids: Sequence[Hashable],
    png_path: str | Path | None = None,
    length: int = ALIGN_LENGTH,
    max_points: int = 3000,
    seed: int = 0,
    title: str = "",
) -> dict[str, Any]:
    """Diversity numbers for any set of policies, and the t-SNE PNG when `png_path` is given.

    `trajectories` are `joint_pos [H, n_hands, 24]` arrays (see `load_joint_pos`).
    """
    mean, n_pairs = mean_pairwise_distance(trajectories, policy_ids, length)
    report: dict[str, Any] = {
        "mean_pairwise_distance": mean,
        "rms_step_distance": mean / np.sqrt(length),
        "pairs": n_pairs,
        "align_length": length,
        "trajectories": len(trajectories),
        "policies": len(set(policy_ids)),
        "tsne_png": None,
    }
    if png_path is not None:
        emb, labels = tsne_embedding(trajectories, policy_ids, max_points=max_points, seed=seed)
        report["tsne_png"] = str(plot_tsne(emb, labels, png_path, title))
    return report
