"""Row ids as the API accepts them: 1 .. 2^63 - 1, the range of a signed 64-bit primary key.

A larger number cannot be bound as a parameter on SQLite (OverflowError) or PostgreSQL (bigint),
so it is refused with 422 at the edge, in path, query and body alike.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import Field

MAX_ID = 2**63 - 1

RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
"""A row id in a request body."""

PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
"""A row id in a route's path."""

QueryId = Annotated[int, Query(ge=1, le=MAX_ID)]
"""A row id in a query string."""
