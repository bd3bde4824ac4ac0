"""Row ids as the API accepts them: 1 .. 2^53 - 1, in path, query and body alike; others get 422.

2^53 - 1 is the largest integer that every JSON parser reads exactly (RFC 8259, section 6: a
client that parses numbers as doubles, as JavaScript does, reads 2^63 - 1 and 2^63 + 1000 as the
same number), so the documented bound means the same to every client. It is also far inside what
SQLite and PostgreSQL can bind (2^63 - 1; a larger number was an OverflowError, a 500).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path, Query
from pydantic import Field

MAX_ID = 2**53 - 1

RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
"""A row id in a request body."""

PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
"""A row id in a route's path."""

QueryId = Annotated[int, Query(ge=1, le=MAX_ID)]
"""A row id in a query string."""
