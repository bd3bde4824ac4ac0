"""Preference export at scale: labels/s and peak RSS of the streamed zip.

    .venv/bin/python bench/export.py [--labels 1000000] [--labelers 10]

Seeds a SQLite database (pairs x labelers labels, a real .npz per trajectory), then runs
``dexprefs export`` in a fresh process so that its peak RSS is the export's alone. Goal: 1M
labels in < 60 s and < 500 MB. The baseline is the same process exporting 1/10 of the labels:
a streamed export keeps ``peak RSS ratio`` near 1. Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.lib.seeding import seed  # noqa: E402
from server.migrate import upgrade  # noqa: E402

MEASURE = """
import resource, sys, time
from dexprefs.cli import app
start = time.perf_counter()
try:
    app(["export", "--out", sys.argv[1]], standalone_mode=False)
finally:
    print(f"EXPORT {time.perf_counter() - start:.3f} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}", flush=True)
"""


def run_export(labels: int, labelers: int, folder: Path) -> dict[str, float]:
    pairs = labels // labelers
    url = f"sqlite:///{folder / 'db.sqlite'}"
    upgrade(url)
    started = time.perf_counter()
    seeded = seed(
        url,
        labelers=labelers,
        pairs=pairs,
        labels_per_pair=labelers,
        label_everything=True,
        artifacts_dir=folder / "artifacts",
    )
    seed_s = time.perf_counter() - started
    env = os.environ | {
        "DEXPREFS_DATABASE_URL": url,
        "DEXPREFS_ARTIFACTS_DIR": str(folder / "artifacts"),
        "DEXPREFS_SECRET_KEY": "bench-" + "k" * 40,
    }
    out = folder / "export.zip"
    result = subprocess.run(
        [sys.executable, "-c", MEASURE, str(out)], env=env, cwd=folder, capture_output=True, text=True
    )
    line = next((ln for ln in result.stdout.splitlines() if ln.startswith("EXPORT ")), None)
    if result.returncode != 0 or line is None:
        raise SystemExit(f"export failed: {result.stderr[-2000:]}")
    _, seconds, rss_kb = line.split()
    with zipfile.ZipFile(out) as archive:
        names = archive.namelist()
    assert "labels.parquet" in names and len([n for n in names if n.startswith("arrays/")]) == pairs + 1
    measured = {
        "labels": seeded.labels,
        "seconds": float(seconds),
        "labels_per_s": seeded.labels / float(seconds),
        "peak_rss_mb": int(rss_kb) / 1024,
        "zip_mb": out.stat().st_size / 1e6,
        "seed_s": seed_s,
    }
    print(
        f"{seeded.labels:>9,d} labels: {measured['seconds']:.1f} s, {measured['labels_per_s']:,.0f} labels/s, "
        f"peak RSS {measured['peak_rss_mb']:.0f} MB, zip {measured['zip_mb']:.0f} MB (seeded in {seed_s:.0f} s)",
        flush=True,
    )
    return measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labels", type=int, default=1_000_000)
    parser.add_argument("--labelers", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-export-") as tmp:
        small = run_export(args.labels // 10, args.labelers, Path(tmp) / "small")
        full = run_export(args.labels, args.labelers, Path(tmp) / "full")
    print(
        json.dumps(
            {
                "metric": "export_labels_per_s",
                "value": round(full["labels_per_s"], 1),
                "baseline": round(small["labels_per_s"], 1),
                "ratio": round(full["labels_per_s"] / small["labels_per_s"], 3),
                "unit": "labels/s",
                "labels": full["labels"],
                "seconds": round(full["seconds"], 2),
                "peak_rss_mb": round(full["peak_rss_mb"], 1),
                "peak_rss_mb_at_tenth": round(small["peak_rss_mb"], 1),
                "peak_rss_ratio": round(full["peak_rss_mb"] / small["peak_rss_mb"], 3),
            }
        )
    )


if __name__ == "__main__":
    main()
