"""Settings shared by the API process, the workers and the CLI.

Every value can be set in the environment with the prefix ``DEXPREFS_`` (``DEXPREFS_DATABASE_URL``)
or in a ``.env`` file in the working directory. The default file paths (database, broker, result
backend, artifacts, development secret) lie in ``data_dir``, made absolute when the settings load.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

PLACEHOLDER_SECRET = "change-me"
DEFAULT_DATA_DIR = Path("var")
DATA_DIR_DEFAULTS = ("database_url", "broker_url", "result_backend", "artifacts_dir")
"""Settings whose default lies in ``data_dir``; an explicit value is used as given."""


def _in_data_dir(template: str) -> Callable[[dict[str, Any]], str]:
    """A default factory: ``template`` with ``{dir}`` replaced by the (already absolute) data_dir."""

    def build(data: dict[str, Any]) -> str:
        # data_dir is declared first, so pydantic has validated it before these factories run
        return template.format(dir=data.get("data_dir", DEFAULT_DATA_DIR.resolve()))

    return build


def _artifacts_in_data_dir(data: dict[str, Any]) -> Path:
    return Path(data.get("data_dir", DEFAULT_DATA_DIR.resolve())) / "artifacts"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DEXPREFS_", env_file=".env", extra="ignore")

    environment: Literal["development", "test", "production"] = "development"
    """`production` refuses the placeholder secret key."""

    data_dir: Path = Field(default=DEFAULT_DATA_DIR, validate_default=True)
    """Where the default files live (``dexprefs.db``, ``broker.db``, ``results.db``, ``artifacts/``,
    ``secret_key``, ``initial-admin-password``); a relative path is resolved against the working
    directory once, when the settings load, and the folder is created when a default uses it."""

    database_url: str = Field(default_factory=_in_data_dir("sqlite:///{dir}/dexprefs.db"))
    """SQLAlchemy URL: a SQLite file in ``data_dir`` by default, ``postgresql+psycopg://...`` in
    production."""

    database_pool_size: int = Field(default=20, ge=1, le=500)
    """Pooled connections per process (SQLite: twice this, as its connections are cheap), and as
    many more on demand."""

    database_pool_timeout: float = Field(default=30.0, gt=0)
    """Seconds a request waits for a pooled connection before it fails with 500."""

    broker_url: str = Field(default_factory=_in_data_dir("sqla+sqlite:///{dir}/broker.db"))
    """Celery broker. kombu's SQLAlchemy transport on a SQLite file in ``data_dir`` needs no server (it polls once a
    second and never redelivers a message whose worker was killed: durability comes from job rows);
    a ``redis://`` URL in production."""

    result_backend: str = Field(default_factory=_in_data_dir("db+sqlite:///{dir}/results.db"))
    """Celery result backend (only used for ad-hoc results; progress lives in job rows); a SQLite
    file in ``data_dir`` by default."""

    artifacts_dir: Path = Field(default_factory=_artifacts_in_data_dir)
    """Trajectories (.npz), videos, checkpoints and reward models; ``data_dir/artifacts`` by default."""

    secret_key: str = PLACEHOLDER_SECRET
    """Signs access tokens, session cookies and media URLs."""

    access_token_minutes: int = Field(default=12 * 60, ge=1)
    """Lifetime of a bearer token or a page session."""

    account_cache_seconds: float = Field(default=5.0, ge=0.0, le=300.0)
    """How long a process remembers that a token's account is active, instead of reading it per
    request; 0 reads it every time. No route changes an account's role or deactivates it."""

    login_failures_per_user: int = Field(default=10, ge=1, le=10_000)
    """Wrong passwords for one username within ``login_window_seconds`` before it is locked."""

    login_failures_per_ip: int = Field(default=50, ge=1, le=100_000)
    """Failed logins from one client address within the window before the address is locked."""

    login_window_seconds: int = Field(default=15 * 60, ge=1)
    """The window failures are counted in."""

    login_lockout_seconds: int = Field(default=15 * 60, ge=1)
    """How long a locked username or address gets 429 (with ``Retry-After``), right password or not."""

    torch_threads: int = Field(default=1, ge=1, le=256)
    """Intra-op threads of torch in each worker process (PPO and RM updates). One thread per process
    keeps a shared machine's cores for the simulator and the other workers: with two threads on 2
    busy cores a HandOver PPO update took 3.5-4.9 s instead of about 0.1 s. Raise it on a
    dedicated multi-core box."""

    lease_seconds: int = Field(default=10 * 60, ge=5)
    """How long a labeler holds a pair before it goes back to the queue."""

    labels_per_pair: int = Field(default=1, ge=1, le=50)
    """Labels wanted per pair when a batch does not say."""

    require_full_view: bool = True
    """The labeling page enables the answer buttons only after both clips played through once."""

    repeat_fraction: float = Field(default=0.1, ge=0.0, le=1.0)
    """Share of answers that come back to the same labeler later, sides swapped (self-consistency)."""

    repeat_delay_seconds: int = Field(default=300, ge=0)
    """How long a repeat pair waits before it can be served."""

    media_url_seconds: int = Field(default=2 * 60 * 60, ge=60)
    """Lifetime of a signed media URL, at least; its expiry is rounded up to a step of a quarter of
    this, at most 5 minutes (``server.security.sign_media_path``)."""

    max_upload_mb: int = Field(default=512, ge=1)
    """Largest trajectory upload (arrays plus video) accepted."""

    max_npz_uncompressed_mb: int = Field(default=1024, ge=1)
    """Largest total size the arrays of an uploaded ``.npz`` may unpack to."""

    # Upper bounds of an iteration's training configs (server/schemas/training_configs.py): the
    # sane ceilings of today, kept here so that an admin with a bigger machine can raise them.
    max_env_steps: int = Field(default=10**10, ge=1)
    """Largest ``ppo.env_steps`` / ``finetune_ppo.env_steps`` budget of an iteration."""

    max_total_iterations: int = Field(default=10_000_000, ge=1)
    """Largest ``total_iterations`` (PPO updates) of an iteration's ``ppo`` / ``finetune_ppo``."""

    max_num_envs: int = Field(default=65_536, ge=1)
    """Largest ``num_envs`` (parallel simulations per policy) of ``ppo`` / ``finetune_ppo``."""

    max_rollout_steps: int = Field(default=1000, ge=1)
    """Largest ``rollout_steps`` (steps per env per PPO update) of ``ppo`` / ``finetune_ppo``."""

    max_eval_episodes: int = Field(default=4096, ge=0)
    """Largest ``eval_episodes`` of ``ppo`` / ``finetune_ppo``."""

    max_rm_steps: int = Field(default=100_000_000, ge=1)
    """Largest ``rm.max_steps`` (reward-model gradient steps)."""

    max_rm_batch_size: int = Field(default=1_000_000, ge=1)
    """Largest ``rm.batch_size``."""

    max_rm_ensemble_size: int = Field(default=32, ge=1)
    """Largest ``rm.ensemble_size`` (reward models trained per iteration)."""

    demo_seeds_per_task: int = Field(default=6, ge=2, le=50)
    """Scripted rollouts per task that ``dexprefs demo`` (first ``make run``) renders."""

    demo_max_steps: int = Field(default=120, ge=10, le=600)
    """Longest demo rollout in control steps (60 Hz); clips play at 30 fps, so twice as long."""

    iteration_poll_seconds: float = Field(default=30.0, gt=0)
    """How often Celery beat runs ``iteration.tick`` (reaper and orchestrator poll)."""

    stale_job_seconds: float = Field(default=60.0, gt=0)
    """A running job whose heartbeat is older than this lost its worker and is sent again."""

    queued_job_seconds: float = Field(default=600.0, gt=0)
    """A job still queued this long after its message went out is sent again (the message may be
    lost; if it only waits behind busy workers, the extra copy does nothing)."""

    sqlite_synchronous: Literal["OFF", "NORMAL", "FULL"] = "NORMAL"
    """SQLite fsync policy in WAL mode. NORMAL never loses a commit when a process dies (what the
    kill test checks); FULL also survives a power cut at the cost of one fsync per commit."""

    @field_validator("data_dir")
    @classmethod
    def _absolute_data_dir(cls, folder: Path) -> Path:
        # Resolved once here, so a process that changes directory later (or a worker started
        # elsewhere with the same DEXPREFS_DATA_DIR) still opens the same files.
        return folder.expanduser().resolve()

    @model_validator(mode="after")
    def _create_data_dir(self) -> Settings:
        # SQLite and kombu's SQLAlchemy transport cannot open a file in a missing folder
        # ("unable to open database file", first seen when an iteration's message was sent).
        if any(name not in self.model_fields_set for name in DATA_DIR_DEFAULTS):
            self.data_dir.mkdir(parents=True, exist_ok=True)
        return self

    @model_validator(mode="after")
    def _refuse_placeholder_secret(self) -> Settings:
        if self.secret_key != PLACEHOLDER_SECRET:
            return self
        if self.environment == "production":
            raise ValueError(
                "DEXPREFS_SECRET_KEY is the placeholder; set a long random value in production "
                "(python -c 'import secrets; print(secrets.token_urlsafe(48))')"
            )
        self.secret_key = _development_secret(self.data_dir)
        return self

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")


def _development_secret(folder: Path) -> str:
    """A random key kept in ``folder/secret_key`` (the data directory), shared by the API and the
    workers that use it, so that development never signs with a guessable placeholder."""
    path = folder / "secret_key"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError), open(path, "x") as fh:
            fh.write(secrets.token_urlsafe(48))
            os.chmod(path, 0o600)
    return path.read_text().strip()


@lru_cache
def get_settings() -> Settings:
    return Settings()
