"""The preference dataset as one streamed zip (README.md, REST contract).

The zip is produced while it is sent: rows are read from the database in chunks, written as
Parquet row groups into the zip entry, and the compressed bytes are handed to the response as
they appear, so memory stays flat however many labels there are. This module says what goes in
the zip (the tables' columns and records, the JSON files, the card); ``export_zip.py`` writes the
entries.

Contents: ``labels.parquet`` (one row per label), ``labelers.parquet`` (one row per labeler with
labels in the export, with the account's ``profile``: a synthetic teacher's parameters, and the
estimates of the newest reward model trained with a labeler model),
``pairs.parquet``, ``trajectories.parquet``, ``policies.parquet``, ``arrays/<trajectory_id>.npz``,
``configs.json``, ``metadata.json`` and a dataset card ``README.md``.
"""

from __future__ import annotations

import json
import subprocess
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import pyarrow as pa
from sqlalchemy.orm import Session

from server.artifacts import ArtifactStore
from server.db.models import RewardModel
from server.repositories import exports as exports_repo
from server.repositories import iterations as iterations_repo
from server.repositories import labels as labels_repo
from server.repositories import reward_models as reward_models_repo
from server.services.export_zip import ZipSink, write_parquet, write_stored_files

CHUNK_ROWS = 20_000

LABEL_SCHEMA = pa.schema(
    [
        ("label_id", pa.int64()),
        ("pair_id", pa.int64()),
        ("batch_id", pa.int64()),
        ("task", pa.string()),
        ("labeler_id", pa.int64()),
        ("labeler", pa.string()),
        ("choice", pa.string()),
        ("left_trajectory_id", pa.int64()),
        ("right_trajectory_id", pa.int64()),
        ("preferred_trajectory_id", pa.int64()),
        ("watch_ms", pa.int64()),
        ("tags", pa.list_(pa.string())),
        ("created_at", pa.timestamp("us", tz="UTC")),
    ]
)
LABELER_SCHEMA = pa.schema(
    [
        ("labeler_id", pa.int64()),
        ("labeler", pa.string()),
        ("role", pa.string()),
        ("active", pa.bool_()),
        ("labels", pa.int64()),
        ("profile", pa.string()),
        ("created_at", pa.timestamp("us", tz="UTC")),
        ("rm_flip_probability", pa.float64()),
        ("rm_temperature", pa.float64()),
    ]
)
"""``profile`` is the account's JSON profile as text (null when it has none); a synthetic teacher's
holds ``{"teacher": {criterion, beta, eps, threshold, gamma, skip_threshold, seed, ...}}``.
``rm_flip_probability`` (eps_u, labeler model ``mistake``) and ``rm_temperature`` (beta_u,
``temperature``) are the estimates of the reward model named in ``metadata.json`` under
``labeler_model``, null without one or for a labeler outside its training split."""
PAIR_SCHEMA = pa.schema(
    [
        ("pair_id", pa.int64()),
        ("batch_id", pa.int64()),
        ("purpose", pa.string()),
        ("task", pa.string()),
        ("trajectory_a_id", pa.int64()),
        ("trajectory_b_id", pa.int64()),
        ("labels_wanted", pa.int64()),
        ("labels_count", pa.int64()),
        ("gold_preferred_id", pa.int64()),
        ("repeat_of_id", pa.int64()),
        ("pair_selection", pa.string()),
        ("selection_score", pa.float64()),
        ("selected_uniformly", pa.bool_()),
    ]
)
TRAJECTORY_SCHEMA = pa.schema(
    [
        ("trajectory_id", pa.int64()),
        ("task", pa.string()),
        ("policy_id", pa.int64()),
        ("checkpoint_id", pa.int64()),
        ("seed", pa.int64()),
        ("length", pa.int64()),
        ("n_hands", pa.int64()),
        ("success", pa.bool_()),
        ("episode_return", pa.float64()),
        ("arrays_file", pa.string()),
    ]
)
POLICY_SCHEMA = pa.schema(
    [
        ("policy_id", pa.int64()),
        ("iteration_id", pa.int64()),
        ("task", pa.string()),
        ("seed", pa.int64()),
        ("kind", pa.string()),
        ("name", pa.string()),
        ("parent_id", pa.int64()),
    ]
)


@lru_cache
def code_version() -> str:
    try:
        package = version("dexprefs")
    except PackageNotFoundError:
        package = "unknown"
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{package}+{commit}" if commit else package


@dataclass(frozen=True)
class _Table:
    """One Parquet table of the zip: its entry, its columns, its rows and how a row becomes a record."""

    name: str
    schema: pa.Schema
    rows: Callable[[Session, int | None, int], exports_repo.Chunks]
    """The ``exports_repo`` function that reads the rows, in chunks."""
    record: Callable[[Sequence[Any]], dict[str, Any]]


def stream_preferences(
    open_session: Callable[[], Session], store: ArtifactStore, batch_id: int | None
) -> Iterator[bytes]:
    """The export zip of ``batch_id``'s pairs (None: every pair), as compressed bytes while it is
    written: the five Parquet tables, the arrays, ``configs.json``, ``metadata.json``, the card."""
    sink = ZipSink()
    with (
        open_session() as session,
        zipfile.ZipFile(sink, mode="w", compression=zipfile.ZIP_DEFLATED) as archive,
    ):
        estimates = _LabelerEstimates.newest(session)
        arrays: list[tuple[str, str]] = []
        counts: dict[str, int] = {}
        for table in _tables(estimates, arrays):
            chunks = table.rows(session, batch_id, CHUNK_ROWS)
            rows = yield from write_parquet(archive, sink, table.name, table.schema, chunks, table.record)
            counts[table.name.removesuffix(".parquet")] = rows
        missing_arrays = yield from write_stored_files(archive, sink, store, arrays)
        archive.writestr("configs.json", json.dumps(_configs(session, batch_id), indent=2, default=str))
        metadata = _metadata(session, batch_id, counts, len(arrays), missing_arrays, estimates)
        archive.writestr("metadata.json", json.dumps(metadata, indent=2, default=str))
        archive.writestr("README.md", dataset_card(metadata))
        yield sink.take()
    yield sink.take()


def _tables(estimates: _LabelerEstimates, arrays: list[tuple[str, str]]) -> list[_Table]:
    """The five tables, in the order they are written. ``arrays`` gets, while the trajectories
    are written, each one's ``(arrays/<trajectory_id>.npz, npz path in the store)``."""

    def trajectory_record(row: Sequence[Any]) -> dict[str, Any]:
        arrays_file = f"arrays/{row[0]}.npz"
        arrays.append((arrays_file, row[9]))
        return dict(zip(TRAJECTORY_SCHEMA.names, [*row[:9], arrays_file], strict=True))

    return [
        _Table("labels.parquet", LABEL_SCHEMA, exports_repo.label_rows, _label_record),
        _Table("labelers.parquet", LABELER_SCHEMA, exports_repo.labeler_rows, estimates.record),
        _Table("pairs.parquet", PAIR_SCHEMA, exports_repo.pair_rows, _pair_record),
        _Table("trajectories.parquet", TRAJECTORY_SCHEMA, exports_repo.trajectory_rows, trajectory_record),
        _Table("policies.parquet", POLICY_SCHEMA, exports_repo.policy_rows, _policy_record),
    ]


def _label_record(row: Sequence[Any]) -> dict[str, Any]:
    """A row of ``exports_repo.label_rows`` as a ``labels.parquet`` record."""
    (lid, pid, bid, task, uid, uname, choice, left, a, b, preferred, watch, tags, created) = row
    return {
        "label_id": lid,
        "pair_id": pid,
        "batch_id": bid,
        "task": task,
        "labeler_id": uid,
        "labeler": uname,
        "choice": str(choice),
        "left_trajectory_id": left,
        "right_trajectory_id": b if left == a else a,
        "preferred_trajectory_id": preferred,
        "watch_ms": watch,
        "tags": list(tags or []),
        "created_at": created,
    }


def _pair_record(row: Sequence[Any]) -> dict[str, Any]:
    """A row of ``exports_repo.pair_rows`` as a ``pairs.parquet`` record."""
    return dict(zip(PAIR_SCHEMA.names, [*row[:2], str(row[2]), *row[3:]], strict=True))


def _policy_record(row: Sequence[Any]) -> dict[str, Any]:
    """A row of ``exports_repo.policy_rows`` as a ``policies.parquet`` record."""
    return dict(zip(POLICY_SCHEMA.names, [*row[:4], str(row[4]), *row[5:]], strict=True))


@dataclass(frozen=True)
class _LabelerEstimates:
    """The per-labeler estimates of the newest reward model trained with a labeler model."""

    reward_model: RewardModel | None
    estimates: dict[str, Any]
    parameter: str | None
    """``"eps"`` (mistake) or ``"beta"`` (temperature)."""
    of: dict[Any, Any]
    """``{labeler_id: estimate}``."""

    @classmethod
    def newest(cls, session: Session) -> _LabelerEstimates:
        estimated_by = reward_models_repo.latest_with_labeler_estimates(session)
        estimates = estimated_by.metrics[reward_models_repo.LABELER_ESTIMATES_KEY] if estimated_by else {}
        parameter = estimates.get("parameter")
        estimate_of = {row.get("labeler_id"): row.get(parameter) for row in estimates.get("labelers", [])}
        return cls(estimated_by, estimates, parameter, estimate_of)

    def record(self, row: Sequence[Any]) -> dict[str, Any]:
        """A row of ``exports_repo.labeler_rows`` as a ``labelers.parquet`` record."""
        uid, uname, role, active, labels, profile, created = row
        return {
            "labeler_id": uid,
            "labeler": uname,
            "role": str(role),
            "active": active,
            "labels": labels,
            "profile": json.dumps(profile, sort_keys=True) if profile is not None else None,
            "created_at": created,
            "rm_flip_probability": self.of.get(uid) if self.parameter == "eps" else None,
            "rm_temperature": self.of.get(uid) if self.parameter == "beta" else None,
        }


def _configs(session: Session, batch_id: int | None) -> dict[str, Any]:
    """``configs.json``: every iteration's config and those of the exported policies."""
    return {
        "iterations": [
            {"id": it.id, "index": it.index, "parent_id": it.parent_id, "config": it.config}
            for it in iterations_repo.all_in_order(session)
        ],
        "policies": [{"id": p.id, "config": p.config} for p in exports_repo.policies(session, batch_id)],
    }


def _metadata(
    session: Session,
    batch_id: int | None,
    counts: dict[str, int],
    arrays: int,
    missing_arrays: int,
    estimates: _LabelerEstimates,
) -> dict[str, Any]:
    """``metadata.json``: format, code version, batch, row counts, labeler model, column names."""
    return {
        "format": "dexprefs-preferences/1",
        "created_at": datetime.now(UTC).isoformat(),
        "code_version": code_version(),
        "batch_id": batch_id,
        "counts": counts | {"arrays": arrays - missing_arrays, "arrays_missing": missing_arrays},
        "labelers": labels_repo.labeler_count(session),
        "labeler_model": None
        if estimates.reward_model is None
        else {"reward_model_id": estimates.reward_model.id, "model": estimates.estimates.get("model")},
        "tables": {
            "labels.parquet": LABEL_SCHEMA.names,
            "labelers.parquet": LABELER_SCHEMA.names,
            "pairs.parquet": PAIR_SCHEMA.names,
            "trajectories.parquet": TRAJECTORY_SCHEMA.names,
            "policies.parquet": POLICY_SCHEMA.names,
        },
    }


def dataset_card(metadata: dict[str, Any]) -> str:
    counts = metadata["counts"]
    return f"""# DexPrefs preference dataset

Human (or synthetic-teacher) preferences between pairs of dexterous-hand trajectories of the same
task: "which hand moves more like a person?", answered Left, Right or Not Sure. Collected with
DexPrefs {metadata["code_version"]} on {metadata["created_at"]}{
        f" for batch {metadata['batch_id']}" if metadata["batch_id"] is not None else ""
    }.

| file | rows | what |
|---|---|---|
| `labels.parquet` | {
        counts.get("labels", 0)
    } | one row per answer: labeler, choice, which trajectory was shown on the left, the preferred trajectory (null for not_sure), watch time, tags |
| `labelers.parquet` | {
        counts.get("labelers", 0)
    } | one row per labeler with labels here: name, role, label count, `profile` (JSON text; a synthetic teacher's criterion and noise parameters under `"teacher"`, null for people), `rm_flip_probability` / `rm_temperature` (the labeler model's estimate of the reward model in `metadata.json` `labeler_model`, else null) |
| `pairs.parquet` | {
        counts.get("pairs", 0)
    } | the pairs shown, with batch purpose (train / eval / gold), labels wanted and received, and how a train batch chose them (`pair_selection`; with a scored selection each pair's `selection_score` and `selected_uniformly`) |
| `trajectories.parquet` | {
        counts.get("trajectories", 0)
    } | task, policy, checkpoint, length, success, return; `arrays_file` names its arrays |
| `policies.parquet` | {counts.get("policies", 0)} | task, seed, kind (original, rm_finetuned, ...), parent |
| `arrays/<id>.npz` | {
        counts.get("arrays", 0)
    } | `joint_pos` [H, n_hands, 24] scaled to [-1, 1], `actions` [H, n_hands, 20], and where recorded `qpos`, `qvel`, `reward`, `success` |
| `configs.json` | | iteration and policy configs |
| `metadata.json` | | counts, column names, code version |

`choice` is relative to the side shown: `left` means `left_trajectory_id` was preferred. Use
`preferred_trajectory_id` to avoid that step; it is null for `not_sure`.

Labels of synthetic teachers (programs labelling through the same API, docs/teachers.md) are told apart by
their labeler: join `labels.parquet` to `labelers.parquet` on `labeler_id`; a teacher's `profile`
is `{{"teacher": {{"criterion", "noise", "beta", "eps", "threshold", "threshold_scale", "gamma",
"skip_threshold", "seed", ...}}}}` (see `docs/teachers.md`).

Load:

```python
import pandas as pd
labels = pd.read_parquet("labels.parquet")
import datasets
ds = datasets.load_dataset("parquet", data_files={{"labels": "labels.parquet"}})
import numpy as np
arrays = np.load("arrays/1.npz")
```
"""
