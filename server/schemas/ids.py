"""Row ids as the API accepts them: 1 .. 2^31 - 1, in path, query and body alike; others get 422.

That is the range of the id columns: ``INTEGER``, 32 bits on PostgreSQL (64 on SQLite). A larger
id was a 500 there ("integer out of range"), and above 2^63 - 1 on SQLite too (OverflowError). The
bound is also far inside the integers that every JSON parser reads exactly (2^53 - 1, RFC 8259
section 6), so it means the same to a client that reads numbers as doubles.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import Field

MAX_ID = 2**31 - 1

RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
"""A row id in a request body."""

PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
"""A row id in a route's path."""

QueryId = Annotated[int, Query(ge=1, le=MAX_ID)]
"""A row id in a query string."""
