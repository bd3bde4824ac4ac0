from __future__ import annotations

from pydantic import BaseModel


class LabelerQuality(BaseModel):
    labeler_id: int
    username: str
    labels: int
    median_watch_ms: float | None
    not_sure_rate: float | None
    gold_labels: int
    gold_accuracy: float | None
    """Share of decisive answers on gold pairs that pick the known-better trajectory."""
    repeats: int
    self_consistency: float | None
    """Share of repeat pairs (sides swapped) answered the same way as the first time."""
    shared_labels: int
    agreement: float | None
    """Share of this labeler's answers that match another labeler's answer on the same pair."""


class LabelQualityReport(BaseModel):
    labelers: list[LabelerQuality]
    pairs_with_two_or_more_labels: int
    krippendorff_alpha: float | None
    """Nominal alpha over (a better, b better, not sure) on pairs with at least two labels."""
