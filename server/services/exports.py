"""The preference dataset as one streamed zip (README.md, REST contract).

The zip is produced while it is sent: rows are read from the database in chunks, written as
Parquet row groups into the zip entry, and the compressed bytes are handed to the response as
they appear, so memory stays flat however many labels there are.

Contents: ``labels.parquet`` (one row per label), ``labelers.parquet`` (one row per labeler with
labels in the export, with the account's ``profile``: a synthetic teacher's parameters, and the
estimates of the newest reward model trained with a labeler model),
``pairs.parquet``, ``trajectories.parquet``, ``policies.parquet``, ``arrays/<trajectory_id>.npz``,
``configs.json``, ``metadata.json`` and a dataset card ``README.md``.
"""

from __future__ import annotations

import json
import subprocess
import time
import zipfile
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from sqlalchemy.orm import Session

from server.artifacts import ArtifactStore, UnsafePathError
from server.db.models import RewardModel
from server.repositories import exports as exports_repo
from server.repositories import iterations as iterations_repo
from server.repositories import labels as labels_repo
from server.repositories import reward_models as reward_models_repo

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


class _Sink:
    """A write-only stream that collects what zipfile writes until the generator takes it."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []

    def write(self, data: bytes) -> int:
        self._chunks.append(bytes(data))
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def take(self) -> bytes:
        data = b"".join(self._chunks)
        self._chunks.clear()
        return data


class _Counted:
    """A zip entry with the ``tell`` that Parquet's writer asks for."""

    def __init__(self, raw: Any) -> None:
        self._raw = raw
        self._position = 0
        self.closed = False

    def write(self, data: bytes) -> int:
        self._raw.write(data)
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def stream_preferences(
    open_session: Callable[[], Session], store: ArtifactStore, batch_id: int | None
) -> Iterator[bytes]:
    """The export zip of ``batch_id``'s pairs (None: every pair), as compressed bytes while it is
    written: the five Parquet tables, the arrays, ``configs.json``, ``metadata.json``, the card."""
    sink = _Sink()
    with (
        open_session() as session,
        zipfile.ZipFile(sink, mode="w", compression=zipfile.ZIP_DEFLATED) as archive,
    ):
        counts: dict[str, int] = {}
        yield from _labels_table(archive, sink, session, batch_id, counts)
        estimates = _LabelerEstimates.newest(session)
        yield from _labelers_table(archive, sink, session, batch_id, estimates, counts)
        yield from _pairs_table(archive, sink, session, batch_id, counts)
        arrays: list[tuple[int, str]] = []
        yield from _trajectories_table(archive, sink, session, batch_id, arrays, counts)
        yield from _policies_table(archive, sink, session, batch_id, counts)
        missing_arrays = yield from _write_arrays(archive, sink, store, arrays)
        archive.writestr("configs.json", json.dumps(_configs(session, batch_id), indent=2, default=str))
        metadata = _metadata(session, batch_id, counts, len(arrays), missing_arrays, estimates)
        archive.writestr("metadata.json", json.dumps(metadata, indent=2, default=str))
        archive.writestr("README.md", dataset_card(metadata))
        yield sink.take()
    yield sink.take()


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


def _labels_table(
    archive: zipfile.ZipFile, sink: _Sink, session: Session, batch_id: int | None, counts: dict[str, int]
) -> Iterator[bytes]:
    """``labels.parquet``: one row per label."""
    rows = exports_repo.label_rows(session, batch_id, CHUNK_ROWS)
    yield from _write_table(archive, sink, "labels.parquet", LABEL_SCHEMA, rows, _label_record, counts)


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


def _labelers_table(
    archive: zipfile.ZipFile,
    sink: _Sink,
    session: Session,
    batch_id: int | None,
    estimates: _LabelerEstimates,
    counts: dict[str, int],
) -> Iterator[bytes]:
    """``labelers.parquet``: one row per labeler with labels in the export."""
    rows = exports_repo.labeler_rows(session, batch_id, CHUNK_ROWS)
    yield from _write_table(archive, sink, "labelers.parquet", LABELER_SCHEMA, rows, estimates.record, counts)


def _pairs_table(
    archive: zipfile.ZipFile, sink: _Sink, session: Session, batch_id: int | None, counts: dict[str, int]
) -> Iterator[bytes]:
    """``pairs.parquet``: one row per pair."""
    rows = exports_repo.pair_rows(session, batch_id, CHUNK_ROWS)
    yield from _write_table(
        archive,
        sink,
        "pairs.parquet",
        PAIR_SCHEMA,
        rows,
        lambda r: dict(zip(PAIR_SCHEMA.names, [*r[:2], str(r[2]), *r[3:]], strict=True)),
        counts,
    )


def _trajectories_table(
    archive: zipfile.ZipFile,
    sink: _Sink,
    session: Session,
    batch_id: int | None,
    arrays: list[tuple[int, str]],
    counts: dict[str, int],
) -> Iterator[bytes]:
    """``trajectories.parquet``: one row per trajectory in the pairs; ``arrays`` gets each one's
    ``(trajectory_id, npz_path)``."""

    def trajectory_record(row: Sequence[Any]) -> dict[str, Any]:
        arrays.append((row[0], row[9]))
        return dict(zip(TRAJECTORY_SCHEMA.names, [*row[:9], f"arrays/{row[0]}.npz"], strict=True))

    rows = exports_repo.trajectory_rows(session, batch_id, CHUNK_ROWS)
    yield from _write_table(
        archive, sink, "trajectories.parquet", TRAJECTORY_SCHEMA, rows, trajectory_record, counts
    )


def _policies_table(
    archive: zipfile.ZipFile, sink: _Sink, session: Session, batch_id: int | None, counts: dict[str, int]
) -> Iterator[bytes]:
    """``policies.parquet``: one row per policy of those trajectories."""
    rows = exports_repo.policy_rows(session, batch_id, CHUNK_ROWS)
    yield from _write_table(
        archive,
        sink,
        "policies.parquet",
        POLICY_SCHEMA,
        rows,
        lambda r: dict(zip(POLICY_SCHEMA.names, [*r[:4], str(r[4]), *r[5:]], strict=True)),
        counts,
    )


def _write_arrays(
    archive: zipfile.ZipFile, sink: _Sink, store: ArtifactStore, arrays: list[tuple[int, str]]
) -> Generator[bytes, None, int]:
    """``arrays/<trajectory_id>.npz`` for each stored file; returns how many were missing."""
    missing_arrays = 0
    for trajectory_id, relative in arrays:
        try:
            source = store.path(relative)
        except UnsafePathError:
            source = None
        if source is None or not source.is_file():
            missing_arrays += 1
            continue
        # Stored, not deflated: float arrays hardly compress, and deflating them would cost most
        # of the export's time.
        entry = zipfile.ZipInfo(f"arrays/{trajectory_id}.npz", date_time=time.gmtime()[:6])
        entry.compress_type = zipfile.ZIP_STORED
        with open(source, "rb") as src, archive.open(entry, "w", force_zip64=True) as dst:
            while block := src.read(1 << 20):
                dst.write(block)
                yield sink.take()
    return missing_arrays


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


def _write_table(
    archive: zipfile.ZipFile,
    sink: _Sink,
    name: str,
    schema: pa.Schema,
    chunks: Iterable[Sequence[Sequence[Any]]],
    to_row: Callable[[Sequence[Any]], dict[str, Any]],
    counts: dict[str, int],
) -> Iterator[bytes]:
    rows = 0
    with archive.open(name, "w", force_zip64=True) as raw:
        entry = _Counted(raw)
        with pq.ParquetWriter(entry, schema) as writer:
            for chunk in chunks:
                records = [to_row(row) for row in chunk]
                writer.write_batch(pa.RecordBatch.from_pylist(records, schema=schema))
                rows += len(records)
                yield sink.take()
    counts[name.removesuffix(".parquet")] = rows
    yield sink.take()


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
