"""Labels turned into the reward model's training and validation windows, split by pair.

A pair id goes to validation when a salted hash of it falls below ``val_fraction``. The split
therefore never depends on which other pairs exist, so as labels accumulate over iterations a
validation pair stays a validation pair, and a warm-started RM has never trained on any of its
parent's validation pairs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from worker.training.rm.config import RMTrainConfig
from worker.training.rm.windows import (
    LabelledPair,
    PreferencePair,
    WindowDataset,
    build_window_dataset,
    to_preferences,
)


def split_fraction(pair_id: Hashable, salt: str) -> float:
    """A fixed pseudo-random number in [0, 1) for a pair id (blake2b of salt and str(id))."""
    digest = hashlib.blake2b(f"{salt}:{pair_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") / 2.0**64


def validation_mask(pair_ids: Sequence[Hashable], val_fraction: float, salt: str) -> np.ndarray:
    """bool [len(pair_ids)]: true for entries whose pair id is held out for validation.

    Entries with the same pair id (several labelers) always land on the same side. When the
    hash puts no pair in validation although ``val_fraction > 0`` and there are at least two
    distinct pairs (tiny data sets), the pair with the smallest hash is held out.
    """
    u = np.asarray([split_fraction(p, salt) for p in pair_ids], dtype=np.float64)
    mask = u < val_fraction
    if val_fraction > 0 and not mask.any() and len(set(pair_ids)) >= 2:
        mask = u == u.min()
    return mask


@dataclass(frozen=True)
class PreparedData:
    """Labels turned into train / validation windows, split by pair."""

    train: WindowDataset
    val: WindowDataset | None
    summary: dict[str, int]


def prepare_data(labels: Sequence[LabelledPair | PreferencePair], config: RMTrainConfig) -> PreparedData:
    """Labels -> preference pairs (``not_sure`` per config) -> windows -> split by pair id."""
    prefs = to_preferences(labels, config.not_sure)
    ds = build_window_dataset(prefs, config.window)
    val_mask = validation_mask(ds.pair_ids, config.val_fraction, config.split_salt)
    train = ds.subset(~val_mask)
    val = ds.subset(val_mask) if val_mask.any() else None
    summary = {
        "labels": len(labels),
        "not_sure_dropped": len(labels) - len(prefs),
        "pairs": len(set(ds.pair_ids)),
        "windows": ds.num_windows,
    }
    return PreparedData(train=train, val=val, summary=summary)
