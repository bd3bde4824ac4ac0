"""The teacher loop: lease a pair, download both trajectories' arrays, decide, post the label.

`run_teacher` blocks until the queue is empty (``until_empty``), ``max_labels`` labels are stored,
or ``stop`` says so; it is safe to run one per thread (each has its own HTTP client and RNG).
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import httpx
import numpy as np

from dexprefs.teachers.client import DEFAULT_SERVER, ApiError, TeacherClient
from dexprefs.teachers.criteria import CriterionError
from dexprefs.teachers.noise import Teacher

StopSignal = threading.Event | Callable[[], bool] | None

EXCLUDE_MAX = 4
"""``GET /pairs/next`` takes at most four ``exclude`` ids."""
AVOIDED_PROBES = 8
"""Pairs this run skipped come back from the queue when it releases them (the server keeps no
record of a skip). After this many in a row and nothing new, the queue counts as empty for it."""
SCORE_CACHE = 4096


class TeacherError(Exception):
    """The teacher cannot start: login refused, or the account's stored parameters differ."""


@dataclass
class TeachStats:
    """What one teacher did. ``labels`` counts stored answers per choice."""

    username: str
    teacher: Teacher
    labels: dict[str, int] = field(default_factory=lambda: {"left": 0, "right": 0, "not_sure": 0})
    skipped: int = 0
    """Pairs given back without a label (the skip model), never asked for again by this run."""
    conflicts: int = 0
    """Labels refused with 409 (the lease expired or was taken, or the pair filled up): moved on."""
    errors: int = 0
    pairs_seen: int = 0
    stopped: str = ""
    """Why it ended: ``empty``, ``max_labels``, ``stop`` or ``errors``."""
    last_error: str | None = None
    started: float = field(default_factory=time.monotonic)
    finished: float | None = None

    @property
    def posted(self) -> int:
        return sum(self.labels.values())

    @property
    def elapsed_s(self) -> float:
        return (self.finished or time.monotonic()) - self.started


def _stopped(stop: StopSignal) -> bool:
    if stop is None:
        return False
    if isinstance(stop, threading.Event):
        return stop.is_set()
    return bool(stop())


def _wait(stop: StopSignal, seconds: float) -> bool:
    """Sleep up to ``seconds``; True as soon as ``stop`` says stop."""
    if isinstance(stop, threading.Event):
        return stop.wait(seconds)
    deadline = time.monotonic() + seconds
    while not _stopped(stop):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        time.sleep(min(remaining, 0.05))
    return True


def check_account_profile(client: TeacherClient, username: str, teacher: Teacher) -> None:
    """Raise TeacherError unless the logged-in account's profile holds exactly ``teacher``."""
    profile = client.me().get("profile") or {}
    stored = profile.get("teacher") if isinstance(profile, dict) else None
    if not isinstance(stored, dict):
        raise TeacherError(
            f"account {username!r} has no teacher parameters in its profile; create it with "
            "create_teacher_account (or run with check_profile=False)"
        )
    try:
        same = Teacher.from_profile(stored) == teacher
    except (TypeError, ValueError):
        same = False
    if not same:
        raise TeacherError(
            f"account {username!r} was created with other teacher parameters "
            f"({stored.get('noise', '?')} on {stored.get('criterion', '?')}, seed {stored.get('seed', '?')}); "
            "use a new name for a new teacher"
        )


def run_teacher(
    base_url: str,
    username: str,
    password: str,
    teacher: Teacher,
    *,
    stop: StopSignal = None,
    max_labels: int | None = None,
    until_empty: bool = True,
    poll_seconds: float = 1.0,
    http: httpx.Client | None = None,
    check_profile: bool = True,
    max_errors_in_a_row: int = 10,
    on_progress: Callable[[TeachStats], None] | None = None,
    stats: TeachStats | None = None,
    rng: np.random.Generator | None = None,
) -> TeachStats:
    """Label as ``username`` until the queue is empty / ``max_labels`` / ``stop``; returns the stats.

    "Empty" means nothing is left for this account: while other labelers hold leases on pairs it
    may still get (the server's ``Retry-After`` on an empty answer), it waits for them.

    ``until_empty=False`` polls every ``poll_seconds`` after a 204 (new batches appear while an
    iteration runs) until ``stop`` (an Event or a callable) is set. Raises TeacherError only
    before it starts (login refused; with ``check_profile`` an account whose ``profile`` does not
    hold these parameters). Afterwards failures are counted in the stats: a 409 on a label moves
    on, other errors are retried after a pause, and ``max_errors_in_a_row`` of them end the run.
    Pass ``stats`` to watch the counters from another thread while it runs, and ``rng`` to go on
    with one generator across several runs (default: a fresh ``teacher.rng()`` from its seed).
    """
    stats = stats if stats is not None else TeachStats(username, teacher)
    rng = rng if rng is not None else teacher.rng()
    scores: OrderedDict[int, float] = OrderedDict()
    avoid: set[int] = set()
    recent: OrderedDict[int, None] = OrderedDict()
    avoided_in_a_row = errors_in_a_row = 0

    def remember_avoided(pair_id: int) -> None:
        avoid.add(pair_id)
        recent[pair_id] = None
        recent.move_to_end(pair_id)
        while len(recent) > EXCLUDE_MAX:
            recent.popitem(last=False)

    def score(client: TeacherClient, trajectory_id: int) -> float:
        if trajectory_id in scores:
            scores.move_to_end(trajectory_id)
            return scores[trajectory_id]
        value = teacher.score(client.arrays(trajectory_id))
        scores[trajectory_id] = value
        if len(scores) > SCORE_CACHE:
            scores.popitem(last=False)
        return value

    def handle(client: TeacherClient, pair: dict) -> None:
        started = time.monotonic()
        pair_id = int(pair["pair_id"])
        stats.pairs_seen += 1
        try:
            left = score(client, int(pair["left"]["trajectory_id"]))
            right = score(client, int(pair["right"]["trajectory_id"]))
        except (ApiError, CriterionError) as exc:
            remember_avoided(pair_id)  # a broken trajectory: do not take this pair again
            with contextlib.suppress(ApiError):
                client.release(pair_id)
            status = exc.status if isinstance(exc, ApiError) else 0
            message = exc.message if isinstance(exc, ApiError) else str(exc)
            raise ApiError(status, f"pair {pair_id}: {message}") from None
        decision = teacher.decide(left, right, rng)
        if decision == "skip":
            remember_avoided(pair_id)
            stats.skipped += 1
            client.release(pair_id)
            return
        watch_ms = int((time.monotonic() - started) * 1000)
        status, body = client.post_label(pair_id, decision, uuid.uuid4().hex, watch_ms)
        if status in (200, 201):  # 200: a retried request whose first try was stored
            stats.labels[decision] += 1
        elif status in (404, 409):
            stats.conflicts += 1
        else:
            raise ApiError(status, f"label for pair {pair_id}: {body}")

    client = TeacherClient(base_url, http=http)
    try:
        try:
            client.login(username, password)
            if check_profile:
                check_account_profile(client, username, teacher)
        except ApiError as exc:
            raise TeacherError(str(exc)) from None
        while True:
            if _stopped(stop):
                stats.stopped = "stop"
                break
            if max_labels is not None and stats.posted >= max_labels:
                stats.stopped = "max_labels"
                break
            try:
                pair = client.next_pair(list(recent))
                if pair is not None and int(pair["pair_id"]) in avoid:
                    client.release(int(pair["pair_id"]))
                    remember_avoided(int(pair["pair_id"]))
                    avoided_in_a_row += 1
                    if avoided_in_a_row < AVOIDED_PROBES:
                        continue
                    pair = None  # only pairs this run skipped are left for it
                avoided_in_a_row = 0
                if pair is None:
                    # Retry-After: other labelers hold pairs this one may still get (a pair that
                    # wants two labels, leased by the other teacher); wait for them, then stop.
                    if until_empty and client.retry_after is None:
                        stats.stopped = "empty"
                        break
                    if on_progress is not None:
                        on_progress(stats)
                    if _wait(stop, min(poll_seconds, float(client.retry_after or poll_seconds))):
                        stats.stopped = "stop"
                        break
                    continue
                handle(client, pair)
                errors_in_a_row = 0
            except ApiError as exc:
                stats.errors += 1
                stats.last_error = str(exc)
                errors_in_a_row += 1
                if errors_in_a_row >= max_errors_in_a_row:
                    stats.stopped = "errors"
                    break
                if _wait(stop, min(poll_seconds * errors_in_a_row, 10.0)):
                    stats.stopped = "stop"
                    break
            if on_progress is not None:
                on_progress(stats)
    finally:
        client.close()
        stats.finished = time.monotonic()
    return stats


__all__ = ["DEFAULT_SERVER", "TeachStats", "TeacherError", "check_account_profile", "run_teacher"]
