"""Trajectories and labelled pairs -> aligned window pairs for the reward model (docs/reward_model.md).

A window is M consecutive control steps of one hand, each step the frame
``[24 joint positions, 20 finger actions]`` (44 numbers), flattened time-major:
``window[m * 44 + f] = frame[t0 + m, f]`` -> ``M * 44 = 352`` numbers for M = 8.

A labelled pair (winner tau_1, loser tau_2) of lengths H1, H2 gives the aligned window pairs
``(tau_1[k : k + M], tau_2[k : k + M])`` for ``k = 0 .. min(H1, H2) - M`` and for each hand,
i.e. ``(min(H1, H2) - M + 1) * n_hands`` samples (none when ``min(H1, H2) < M``).

Labels are taken in terms of trajectories (``"a"`` / ``"b"`` / ``"not_sure"``), never in
terms of the side a labeler saw: :class:`PreferencePair` names the preferred trajectory
explicitly, so which video was on the left cannot reach the training target.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

WINDOW = 8
"""M: control steps per window (about 0.33 s of video in the paper)."""
JOINT_DIM = 24
"""Joint positions of one Shadow Hand, scaled to [-1, 1]."""
ACTION_DIM = 20
"""Finger actions of one Shadow Hand, in [-1, 1]."""
FRAME_DIM = JOINT_DIM + ACTION_DIM
"""44 numbers per hand per step."""

Choice = Literal["a", "b", "not_sure"]
NotSurePolicy = Literal["drop", "soft"]


def window_dim(window: int = WINDOW) -> int:
    """Input size of the reward model: ``window * 44`` (352 for M = 8)."""
    return window * FRAME_DIM


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The RM's view of one trajectory: per control step, per hand.

    joint_pos: float32 [H, n_hands, 24], joint positions scaled to [-1, 1].
    actions: float32 [H, n_hands, 20], finger actions in [-1, 1].
    key: optional identity (the trajectory id): trajectories with the same key are stored once
    when windows are built, even if loaded separately for each pair.
    """

    joint_pos: np.ndarray
    actions: np.ndarray
    key: Hashable | None = None

    def __post_init__(self) -> None:
        jp = np.asarray(self.joint_pos, dtype=np.float32)
        act = np.asarray(self.actions, dtype=np.float32)
        if jp.ndim != 3 or jp.shape[2] != JOINT_DIM:
            raise ValueError(f"joint_pos must be [H, n_hands, {JOINT_DIM}], got {jp.shape}")
        if act.ndim != 3 or act.shape[2] != ACTION_DIM:
            raise ValueError(f"actions must be [H, n_hands, {ACTION_DIM}], got {act.shape}")
        if jp.shape[:2] != act.shape[:2]:
            raise ValueError(f"joint_pos {jp.shape} and actions {act.shape} disagree on [H, n_hands]")
        if not (np.isfinite(jp).all() and np.isfinite(act).all()):
            raise ValueError("trajectory holds NaN or inf")
        object.__setattr__(self, "joint_pos", jp)
        object.__setattr__(self, "actions", act)

    @classmethod
    def from_mapping(cls, data: Mapping[str, np.ndarray], key: Hashable | None = None) -> Trajectory:
        """From a dict or an opened ``.npz`` with keys ``joint_pos`` and ``actions``."""
        return cls(joint_pos=np.asarray(data["joint_pos"]), actions=np.asarray(data["actions"]), key=key)

    @property
    def length(self) -> int:
        """H, the number of control steps."""
        return int(self.joint_pos.shape[0])

    @property
    def n_hands(self) -> int:
        return int(self.joint_pos.shape[1])

    def frames(self) -> np.ndarray:
        """[H, n_hands, 44]: joint positions then finger actions, per step and hand."""
        return np.concatenate([self.joint_pos, self.actions], axis=-1)


@dataclass(frozen=True, eq=False)
class LabelledPair:
    """One label as the database holds it, already resolved from shown side to trajectory.

    choice: ``"a"`` (a is more human-like), ``"b"`` or ``"not_sure"``.
    pair_id: the pair's id; labels of one pair always fall in the same split.
    labeler: who answered (the user id), for the labeler models of the loss; None when unknown.
    """

    pair_id: Hashable
    a: Trajectory
    b: Trajectory
    choice: Choice
    labeler: Hashable | None = None


@dataclass(frozen=True, eq=False)
class PreferencePair:
    """A training pair with the preferred trajectory named explicitly.

    target: P(preferred > other) used as the Bradley-Terry target, 1.0 for a decisive
    label and 0.5 for a soft ``not_sure``.
    labeler: who answered, as on :class:`LabelledPair`.
    """

    pair_id: Hashable
    preferred: Trajectory
    other: Trajectory
    target: float = 1.0
    labeler: Hashable | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.target <= 1.0:
            raise ValueError(f"target must be in [0, 1], got {self.target}")
        if self.preferred.n_hands != self.other.n_hands:
            raise ValueError(f"pair {self.pair_id!r}: {self.preferred.n_hands} vs {self.other.n_hands} hands")

    @property
    def decisive(self) -> bool:
        return self.target != 0.5


def to_preference(label: LabelledPair, not_sure: NotSurePolicy = "drop") -> PreferencePair | None:
    """Turn a label into a :class:`PreferencePair`; ``None`` for a dropped ``not_sure``."""
    if label.choice == "a":
        return PreferencePair(label.pair_id, label.a, label.b, 1.0, label.labeler)
    if label.choice == "b":
        return PreferencePair(label.pair_id, label.b, label.a, 1.0, label.labeler)
    if label.choice == "not_sure":
        if not_sure == "drop":
            return None
        if not_sure == "soft":
            return PreferencePair(label.pair_id, label.a, label.b, 0.5, label.labeler)
        raise ValueError(f"not_sure must be 'drop' or 'soft', got {not_sure!r}")
    raise ValueError(
        f"choice must be 'a', 'b' or 'not_sure' (resolve left/right to a/b first), got {label.choice!r}"
    )


def to_preferences(
    labels: Iterable[LabelledPair | PreferencePair], not_sure: NotSurePolicy = "drop"
) -> list[PreferencePair]:
    """Labels -> preference pairs, dropping or softening ``not_sure`` as asked."""
    out: list[PreferencePair] = []
    for label in labels:
        pref = label if isinstance(label, PreferencePair) else to_preference(label, not_sure)
        if pref is not None:
            out.append(pref)
    return out


def num_windows(h1: int, h2: int, n_hands: int = 1, window: int = WINDOW) -> int:
    """Aligned window pairs of a pair of lengths h1, h2: ``max(0, min(h1, h2) - M + 1) * n_hands``."""
    return max(0, min(h1, h2) - window + 1) * n_hands


def sliding_windows(frames: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """[H, n_hands, 44] -> [H - M + 1, n_hands, M * 44], window k = frames k .. k + M - 1."""
    h, n_hands, f = frames.shape
    if h < window:
        return np.zeros((0, n_hands, window * f), dtype=frames.dtype)
    view = np.lib.stride_tricks.sliding_window_view(frames, window, axis=0)  # [K, n_hands, 44, M]
    out = view.transpose(0, 1, 3, 2).reshape(h - window + 1, n_hands, window * f)
    return out if out.flags.writeable else out.copy()  # a reshape that stayed a view is read-only


def padded_step_windows(frames: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """[H, n_hands, 44] -> [H, n_hands, M * 44], window t = the M steps ending at t.

    For t < M - 1 the steps before 0 are filled with the first frame (docs/reward_model.md), so step t
    sees frames ``max(0, t - M + 1 + m)`` for m = 0 .. M - 1.
    """
    pad = np.repeat(frames[:1], window - 1, axis=0)
    out = sliding_windows(np.concatenate([pad, frames], axis=0), window)
    assert out.shape[0] == frames.shape[0]
    return out


def pair_windows(pair: PreferencePair, window: int = WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Aligned windows of one pair: (preferred [K * n_hands, 352], other [K * n_hands, 352]).

    Row ``k * n_hands + hand`` holds window k of that hand in both arrays.
    """
    k = min(pair.preferred.length, pair.other.length) - window + 1
    w1 = sliding_windows(pair.preferred.frames()[: k + window - 1], window)
    w2 = sliding_windows(pair.other.frames()[: k + window - 1], window)
    d = window_dim(window)
    return w1.reshape(-1, d), w2.reshape(-1, d)


@dataclass(frozen=True)
class WindowDataset:
    """All aligned window pairs of a set of preference pairs, stored once as frames.

    Windows are not materialised (that would copy each frame M times): window i of the
    preferred side is ``frames[start_preferred[i] : start_preferred[i] + M]``, flattened.

    frames: float32 [F, 44], every (trajectory, hand) sequence stored contiguously once.
    start_preferred, start_other: int64 [N], first frame row of each window.
    target: float32 [N], P(preferred > other) of the pair the window came from.
    pair_index: int64 [N], index into ``pair_ids``.
    pair_ids: the pairs, in order; ``pair_target[j]`` is pair j's target and ``pair_labelers[j]``
    its labeler (None when unknown). One entry per label: a pair labelled twice appears twice.
    """

    frames: np.ndarray
    start_preferred: np.ndarray
    start_other: np.ndarray
    target: np.ndarray
    pair_index: np.ndarray
    pair_ids: tuple[Hashable, ...]
    pair_target: np.ndarray
    pair_labelers: tuple[Hashable | None, ...]
    window: int = WINDOW

    @property
    def num_windows(self) -> int:
        return int(self.start_preferred.shape[0])

    @property
    def num_pairs(self) -> int:
        return len(self.pair_ids)

    def windows(self, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Materialise windows ``index`` (all by default): two float32 [n, M * 44] arrays."""
        idx = np.arange(self.num_windows) if index is None else np.asarray(index)
        offs = np.arange(self.window)
        w1 = self.frames[self.start_preferred[idx, None] + offs]
        w2 = self.frames[self.start_other[idx, None] + offs]
        d = window_dim(self.window)
        return w1.reshape(-1, d), w2.reshape(-1, d)

    def subset(self, pair_mask: np.ndarray) -> WindowDataset:
        """The windows of the pairs where ``pair_mask`` [num_pairs] is true (frames shared)."""
        pair_mask = np.asarray(pair_mask, dtype=bool)
        assert pair_mask.shape == (self.num_pairs,), pair_mask.shape
        keep = pair_mask[self.pair_index]
        new_index = np.cumsum(pair_mask) - 1
        return WindowDataset(
            frames=self.frames,
            start_preferred=self.start_preferred[keep],
            start_other=self.start_other[keep],
            target=self.target[keep],
            pair_index=new_index[self.pair_index[keep]],
            pair_ids=tuple(p for p, m in zip(self.pair_ids, pair_mask, strict=True) if m),
            pair_target=self.pair_target[pair_mask],
            pair_labelers=tuple(u for u, m in zip(self.pair_labelers, pair_mask, strict=True) if m),
            window=self.window,
        )

    def resample_pairs(self, counts: np.ndarray) -> WindowDataset:
        """Pair j repeated ``counts[j]`` times (a bootstrap sample when counts ~ Multinomial)."""
        counts = np.asarray(counts, dtype=np.int64)
        assert counts.shape == (self.num_pairs,), counts.shape
        order = np.argsort(self.pair_index, kind="stable")
        bounds = np.searchsorted(self.pair_index[order], np.arange(self.num_pairs + 1))
        rows: list[np.ndarray] = []
        new_pair: list[np.ndarray] = []
        ids: list[Hashable] = []
        targets: list[float] = []
        labelers: list[Hashable | None] = []
        for j in np.repeat(np.arange(self.num_pairs), counts):
            rows.append(order[bounds[j] : bounds[j + 1]])
            new_pair.append(np.full(bounds[j + 1] - bounds[j], len(ids), dtype=np.int64))
            ids.append(self.pair_ids[j])
            targets.append(float(self.pair_target[j]))
            labelers.append(self.pair_labelers[j])
        sel = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
        return WindowDataset(
            frames=self.frames,
            start_preferred=self.start_preferred[sel],
            start_other=self.start_other[sel],
            target=self.target[sel],
            pair_index=np.concatenate(new_pair) if new_pair else np.zeros(0, dtype=np.int64),
            pair_ids=tuple(ids),
            pair_target=np.asarray(targets, dtype=np.float32),
            pair_labelers=tuple(labelers),
            window=self.window,
        )

    def summary(self) -> dict[str, int]:
        """Counts for the artifact card: pairs, decisive pairs, windows."""
        return {
            "pairs": self.num_pairs,
            "decisive_pairs": int(np.sum(self.pair_target != 0.5)),
            "windows": self.num_windows,
        }


def build_window_dataset(pairs: Sequence[PreferencePair], window: int = WINDOW) -> WindowDataset:
    """Aligned window pairs of ``pairs``; a trajectory shared by several pairs (same object or
    same ``key``) is stored once."""
    chunks: list[np.ndarray] = []
    offset = 0
    first_row: dict[Hashable, int] = {}  # trajectory key (or object id) -> row of its hand-0 frame 0

    def rows_of(traj: Trajectory) -> int:
        nonlocal offset
        key = ("id", id(traj)) if traj.key is None else ("key", traj.key)
        if key not in first_row:
            # hand-major, so each hand's steps are contiguous: row = first + hand * H + t
            chunks.append(traj.frames().transpose(1, 0, 2).reshape(-1, FRAME_DIM))
            first_row[key] = offset
            offset += traj.length * traj.n_hands
        return first_row[key]

    s1: list[np.ndarray] = []
    s2: list[np.ndarray] = []
    tgt: list[np.ndarray] = []
    pidx: list[np.ndarray] = []
    for j, pair in enumerate(pairs):
        r1, r2 = rows_of(pair.preferred), rows_of(pair.other)
        k = min(pair.preferred.length, pair.other.length) - window + 1
        if k <= 0:
            continue
        n_hands = pair.preferred.n_hands
        ks = np.repeat(np.arange(k), n_hands)  # row k * n_hands + hand, as in pair_windows
        hands = np.tile(np.arange(n_hands), k)
        s1.append(r1 + hands * pair.preferred.length + ks)
        s2.append(r2 + hands * pair.other.length + ks)
        tgt.append(np.full(k * n_hands, pair.target, dtype=np.float32))
        pidx.append(np.full(k * n_hands, j, dtype=np.int64))

    def cat(xs: list[np.ndarray], dtype: type) -> np.ndarray:
        return np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype=dtype)

    frames = np.concatenate(chunks) if chunks else np.zeros((0, FRAME_DIM), dtype=np.float32)
    return WindowDataset(
        frames=frames.astype(np.float32, copy=False),
        start_preferred=cat(s1, np.int64),
        start_other=cat(s2, np.int64),
        target=cat(tgt, np.float32),
        pair_index=cat(pidx, np.int64),
        pair_ids=tuple(p.pair_id for p in pairs),
        pair_target=np.asarray([p.target for p in pairs], dtype=np.float32),
        pair_labelers=tuple(p.labeler for p in pairs),
        window=window,
    )
