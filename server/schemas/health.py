from __future__ import annotations

from pydantic import BaseModel


class ComponentHealth(BaseModel):
    ok: bool
    detail: str


class Health(BaseModel):
    ok: bool
    """True when every component below is."""
    database: ComponentHealth
    broker: ComponentHealth
    result_backend: ComponentHealth
    """The Celery result backend (``DEXPREFS_RESULT_BACKEND``)."""
