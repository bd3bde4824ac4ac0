"""The export streams: peak memory does not grow with the number of labels, and pandas and
Hugging Face datasets load what it writes."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import create_engine, func, select

from bench.lib.seeding import seed
from server.db.models import Label
from server.migrate import upgrade
from tests.conftest import ROOT, TEST_SECRET

MEASURE = (
    "import resource, sys\n"
    "from dexprefs.cli import app\n"
    "app(['export', '--out', sys.argv[1]], standalone_mode=False)\n"
    "print('PEAK_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
)


def _export(folder: Path, labels: int, labelers: int = 20) -> tuple[Path, float, str]:
    url = f"sqlite:///{folder / 'db.sqlite'}"
    upgrade(url)
    seed(
        url,
        labelers=labelers,
        pairs=labels // labelers,
        labels_per_pair=labelers,
        label_everything=True,
        artifacts_dir=folder / "artifacts",
    )
    env = os.environ | {
        "DEXPREFS_DATABASE_URL": url,
        "DEXPREFS_ARTIFACTS_DIR": str(folder / "artifacts"),
        "DEXPREFS_SECRET_KEY": TEST_SECRET,
    }
    out = folder / "export.zip"
    result = subprocess.run(
        [sys.executable, "-c", MEASURE, str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    peak_kb = int(next(line for line in result.stdout.splitlines() if line.startswith("PEAK_KB")).split()[1])
    return out, peak_kb / 1024, url


@pytest.mark.slow
def test_export_of_100k_labels_streams_in_flat_memory_and_loads_in_pandas_and_datasets(tmp_path):
    (tmp_path / "small").mkdir()
    (tmp_path / "large").mkdir()
    _, small_mb, _ = _export(tmp_path / "small", 40_000)
    out, large_mb, url = _export(tmp_path / "large", 100_000)
    # Both runs are past the first 20k-row chunk, so a streamed export peaks at the same level.
    assert large_mb - small_mb < 25, f"peak RSS grew from {small_mb:.0f} MB to {large_mb:.0f} MB"

    extract = tmp_path / "extract"
    with zipfile.ZipFile(out) as archive:
        archive.extractall(extract)
    labels = pd.read_parquet(extract / "labels.parquet")
    engine = create_engine(url)
    with engine.connect() as connection:
        stored = connection.execute(select(func.count(Label.id))).scalar()
        first_ids = connection.execute(select(Label.id, Label.choice).order_by(Label.id).limit(5)).all()
    engine.dispose()
    assert len(labels) == stored == 100_000
    assert labels["label_id"].head(5).tolist() == [row[0] for row in first_ids]
    assert labels["choice"].head(5).tolist() == [str(row[1]) for row in first_ids]

    import datasets

    def load(table: str):
        return datasets.load_dataset(
            "parquet",
            data_files=str(extract / f"{table}.parquet"),
            split="train",
            cache_dir=str(tmp_path / "hf"),
        )

    hf_labels, hf_pairs = load("labels"), load("pairs")
    assert hf_labels.num_rows == 100_000 and hf_pairs.num_rows == 100_000 // 20
    assert set(hf_labels.column_names) >= {
        "label_id",
        "pair_id",
        "labeler_id",
        "choice",
        "left_trajectory_id",
        "watch_ms",
        "tags",
    }
    assert hf_labels[0]["label_id"] == first_ids[0][0]
