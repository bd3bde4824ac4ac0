"""Schemathesis over every operation of the OpenAPI document, against a live server, as an admin and
as a labeler: all its checks (server errors, undocumented statuses, bodies that break their schema,
valid data refused, invalid data accepted, auth ignored, ...) find nothing.

Bounded for CI on two slow cores: ``MAX_EXAMPLES`` generated cases per operation in the fuzzing
phase (the coverage phase adds its boundary and negative cases), a fixed seed so a run can be
replayed, and a timeout per request. ``DEXPREFS_SCHEMATHESIS_SEED`` and
``DEXPREFS_SCHEMATHESIS_EXAMPLES`` pick other inputs and more of them, to search further by hand.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.slow

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")
MAX_EXAMPLES = int(os.environ.get("DEXPREFS_SCHEMATHESIS_EXAMPLES", "25"))
SEED = int(os.environ.get("DEXPREFS_SCHEMATHESIS_SEED", "20261218"))
RUN_TIMEOUT_SECONDS = max(240, 8 * MAX_EXAMPLES)

# positive_data_acceptance sends bodies that the schema allows and expects them to be taken. These
# operations refuse some such bodies with 422 because of a rule that JSON Schema cannot state, so 422
# is an accepted answer there (every other check still applies to them):
# - POST /api/v1/batches: the trajectories must exist and share a task, a pair may not repeat (in
#   either order) or pair a trajectory with itself, gold_preferred has one entry per pair;
# - POST /api/v1/iterations: parent_id must name a done iteration with the tasks, and it excludes
#   from_scratch; ppo / rm / finetune fields are checked against the worker's configs;
# - POST /api/v1/trajectories: the arrays must be an .npz with the contract's arrays, shapes and
#   ranges, the video a playable MP4 or WebM clip with one frame per step at fps.
CONFIG = """
[[operations]]
include-name = ["POST /api/v1/batches", "POST /api/v1/iterations", "POST /api/v1/trajectories"]
checks.positive_data_acceptance.expected-statuses = ["2xx", "3xx", "401", "403", "404", "409", "422", "429"]
"""


def run_schemathesis(document: Path, base_url: str, token: str, folder: Path) -> tuple[dict, str]:
    """The JSON report and the printed output of one ``schemathesis run`` with every check."""
    config = folder / "schemathesis.toml"
    config.write_text(CONFIG)
    report = folder / "report.json"
    command = [
        str(SCHEMATHESIS),
        "--config-file",
        str(config),
        "run",
        str(document),
        "--url",
        base_url,
        "--header",
        f"Authorization: Bearer {token}",
        "--checks",
        "all",
        "--max-examples",
        str(MAX_EXAMPLES),
        "--seed",
        str(SEED),
        "--workers",
        "1",
        "--request-timeout",
        "20",
        "--report",
        "json",
        "--report-json-path",
        str(report),
        "--no-color",
    ]
    # The working directory takes Schemathesis' and Hypothesis' own files.
    done = subprocess.run(
        command, cwd=folder, capture_output=True, text=True, timeout=RUN_TIMEOUT_SECONDS, check=False
    )
    output = done.stdout + done.stderr
    assert report.is_file(), output[-4000:]
    return json.loads(report.read_text()), output


@pytest.mark.parametrize("role", ["admin", "labeler"])
def test_schemathesis_finds_nothing(role, live_server, make_user, make_batch, tmp_path):
    make_batch(n_pairs=3)  # pairs to lease, trajectories and a batch to find, at the first ids
    account = make_user(role)
    document = httpx.get(f"{live_server.url}/openapi.json", timeout=10).json()
    operations = [f"{method.upper()} {path}" for path, item in document["paths"].items() for method in item]
    path = tmp_path / "openapi.json"
    path.write_text(json.dumps(document))

    report, output = run_schemathesis(path, live_server.url, account.headers["Authorization"][7:], tmp_path)

    shown = output[-12_000:]
    assert report["operations"]["tested"] == len(operations) == report["operations"]["total"], shown
    assert report["complete"] and report["stop_reason"] == "completed", shown
    assert report["errors"] == [], shown
    assert report["failures"] == [], shown
    assert report["test_cases"]["generated"] >= len(operations) * 5, shown
    assert report["exit_code"] == 0, shown
