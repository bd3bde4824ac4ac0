"""The simulation's side of the HTTP API: the admin's client and the preference export read back."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from dexprefs.simulate.config import SimulationError


class Api:
    """The admin's view of the server: JSON in, JSON out, a readable error otherwise."""

    def __init__(self, base_url: str, token: str) -> None:
        self.http = httpx.Client(base_url=base_url, headers={"Authorization": f"Bearer {token}"}, timeout=120)

    def request(
        self, method: str, path: str, ok: tuple[int, ...] = (200, 201, 202), **kwargs: Any
    ) -> httpx.Response:
        response = self.http.request(method, path, **kwargs)
        if response.status_code not in ok:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise SimulationError(f"{method} {path}: {response.status_code} {str(detail)[:300]}")
        return response

    def json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self.request(method, path, **kwargs).json()

    def close(self) -> None:
        self.http.close()


# --------------------------------------------------------------------------- exported batches


@dataclass
class ExportedBatch:
    """One batch's preference export, read back: rows as dicts, arrays per trajectory id."""

    pairs: list[dict[str, Any]]
    labels: list[dict[str, Any]]
    trajectories: dict[int, dict[str, Any]]
    policies: dict[int, dict[str, Any]]
    arrays: dict[int, dict[str, np.ndarray]]


def read_export(payload: bytes) -> ExportedBatch:
    import pyarrow.parquet as pq

    def table(archive: zipfile.ZipFile, name: str) -> list[dict[str, Any]]:
        return pq.read_table(io.BytesIO(archive.read(name))).to_pylist()

    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        trajectories = {row["trajectory_id"]: row for row in table(archive, "trajectories.parquet")}
        arrays = {}
        for tid, row in trajectories.items():
            with np.load(io.BytesIO(archive.read(row["arrays_file"]))) as npz:
                arrays[tid] = {key: npz[key] for key in npz.files}
        return ExportedBatch(
            pairs=table(archive, "pairs.parquet"),
            labels=table(archive, "labels.parquet"),
            trajectories=trajectories,
            policies={row["policy_id"]: row for row in table(archive, "policies.parquet")},
            arrays=arrays,
        )


def merge(batches: list[ExportedBatch]) -> ExportedBatch:
    merged = ExportedBatch([], [], {}, {}, {})
    for batch in batches:
        merged.pairs += batch.pairs
        merged.labels += batch.labels
        merged.trajectories |= batch.trajectories
        merged.policies |= batch.policies
        merged.arrays |= batch.arrays
    return merged
