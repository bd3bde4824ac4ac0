"""Bulk-insert labelers, trajectories, a batch of pairs and (optionally) labels, fast.

Rows go in with Core ``insert`` in chunks; one password hash serves every account since the
benchmarks measure labeling and export, not login.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import String, cast, create_engine, insert, literal, select, text

from server.db.base import utcnow
from server.db.models import Batch, BatchPurpose, Choice, Label, Pair, Role, Trajectory, User
from server.security import hash_password

PASSWORD = "bench-password-1"
CHUNK = 20_000


@dataclass(frozen=True)
class Seeded:
    batch_id: int
    labeler_names: list[str]
    pairs: int
    labels: int


def seed(
    url: str,
    *,
    labelers: int,
    pairs: int,
    labels_per_pair: int = 1,
    label_everything: bool = False,
    artifacts_dir: Path | None = None,
    horizon: int = 75,
) -> Seeded:
    """``pairs`` pairs over ``pairs + 1`` trajectories (a chain). With ``label_everything`` each of
    the first ``labels_per_pair`` labelers labels every pair (so labels = pairs * labels_per_pair).
    With ``artifacts_dir`` every trajectory also gets a real ``.npz`` file."""
    if label_everything and labels_per_pair > labelers:
        raise ValueError("labels_per_pair cannot exceed the number of labelers")
    engine = create_engine(url)
    now = utcnow()
    password_hash = hash_password(PASSWORD)
    names = [f"bench-{i}" for i in range(labelers)]
    with engine.begin() as connection:
        connection.execute(
            insert(User),
            [
                {
                    "username": n,
                    "password_hash": password_hash,
                    "role": Role.labeler,
                    "active": True,
                    "created_at": now,
                }
                for n in names
            ],
        )
        user_ids = connection.execute(select(User.id).order_by(User.id)).scalars().all()[-labelers:]
        trajectory_rows = [
            {
                "task": "HandOver",
                "length": horizon,
                "n_hands": 2,
                "npz_path": "",
                "video_status": "none",
                "created_at": now,
            }
            for _ in range(pairs + 1)
        ]
        for start in range(0, len(trajectory_rows), CHUNK):
            connection.execute(insert(Trajectory), trajectory_rows[start : start + CHUNK])
        trajectory_ids = (
            connection.execute(select(Trajectory.id).order_by(Trajectory.id)).scalars().all()[-(pairs + 1) :]
        )
        if artifacts_dir is not None:
            blob = _npz(horizon)
            for tid in trajectory_ids:
                path = artifacts_dir / "trajectories" / str(tid) / "arrays.npz"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(blob)
            path_expr = literal("trajectories/") + cast(Trajectory.id, String) + literal("/arrays.npz")
            connection.execute(
                Trajectory.__table__.update()
                .where(Trajectory.id.in_(trajectory_ids))
                .values(npz_path=path_expr)
            )
        missing = 0 if label_everything else labels_per_pair
        batch_id = connection.execute(
            insert(Batch)
            .values(purpose=BatchPurpose.train, size=pairs, labels_per_pair=labels_per_pair, created_at=now)
            .returning(Batch.id)
        ).scalar_one()
        pair_rows = [
            {"batch_id": batch_id, "task": "HandOver", "trajectory_a_id": trajectory_ids[i], "trajectory_b_id": trajectory_ids[i + 1],
             "labels_wanted": labels_per_pair, "labels_missing": missing, "created_at": now}
            for i in range(pairs)
        ]  # fmt: skip
        for start in range(0, len(pair_rows), CHUNK):
            connection.execute(insert(Pair), pair_rows[start : start + CHUNK])
        labels = 0
        if label_everything:
            pair_ids = (
                connection.execute(select(Pair.id).where(Pair.batch_id == batch_id).order_by(Pair.id))
                .scalars()
                .all()
            )
            rng = np.random.default_rng(0)
            rows: list[dict[str, object]] = []
            for labeler_index in range(labels_per_pair):
                uid = user_ids[labeler_index]
                for index, pid in enumerate(pair_ids):
                    a, b = trajectory_ids[index], trajectory_ids[index + 1]
                    left = a if rng.random() < 0.5 else b
                    choice = (Choice.left, Choice.right, Choice.not_sure)[int(rng.integers(3))]
                    preferred = (
                        None
                        if choice == Choice.not_sure
                        else (left if choice == Choice.left else (b if left == a else a))
                    )
                    rows.append(
                        {"pair_id": pid, "labeler_id": uid, "choice": choice, "left_trajectory_id": left,
                         "preferred_trajectory_id": preferred, "watch_ms": int(rng.integers(2000, 20000)), "tags": [],
                         "client_token": f"seed-{uid}-{pid}", "created_at": now}
                    )  # fmt: skip
                    if len(rows) >= CHUNK:
                        connection.execute(insert(Label), rows)
                        labels += len(rows)
                        rows = []
            if rows:
                connection.execute(insert(Label), rows)
                labels += len(rows)
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as connection:
        # Statistics, as autovacuum keeps them for a table that grew over time: without them
        # PostgreSQL plans the queue query as a scan and sort of every pair (25-70 ms at 60k
        # pairs instead of 0.5 ms) until autovacuum gets round to the fresh tables.
        connection.execute(text("ANALYZE"))
    engine.dispose()
    return Seeded(batch_id, names, pairs, labels)


def _npz(horizon: int) -> bytes:
    rng = np.random.default_rng(1)
    buffer = io.BytesIO()
    np.savez(
        buffer,
        joint_pos=rng.uniform(-1, 1, (horizon, 2, 24)).astype(np.float32),
        actions=rng.uniform(-1, 1, (horizon, 2, 20)).astype(np.float32),
    )
    return buffer.getvalue()
