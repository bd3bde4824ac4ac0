"""The label API's two routes with no database: the ceiling that HTTP, FastAPI and the load
generator leave on this machine, for ``bench/label_api.py`` to divide by.

Same paths, same bearer-token check, same request validation and the same response shapes as
the real routes (``server/api/routes/pairs.py`` and ``labels.py``); the answers are made up.

    python -m uvicorn bench.lib.noop_label_server:app --port 8000
"""

from __future__ import annotations

import itertools
import os
from datetime import UTC, datetime, timedelta
from typing import Annotated

from fastapi import Depends, FastAPI, HTTPException, status
from fastapi.security import OAuth2PasswordBearer

from server.schemas.labels import LabelCreate, LabelPublic
from server.schemas.pairs import PairPublic, PairSide
from server.security import decode_access_token

SECRET = os.environ.get("DEXPREFS_SECRET_KEY", "bench-" + "k" * 40)

app = FastAPI()
bearer = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token")
ids = itertools.count(1)


async def caller(token: Annotated[str, Depends(bearer)]) -> int:  # as server/api/deps.py: no thread hop
    claims = decode_access_token(token, SECRET)
    if claims is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not authenticated")
    return claims.user_id


@app.get("/healthz")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


@app.get("/api/v1/pairs/next", response_model=PairPublic)
def next_pair(user_id: Annotated[int, Depends(caller)]) -> PairPublic:
    pair_id = next(ids)
    return PairPublic(
        pair_id=pair_id,
        task="HandOver",
        left=PairSide(trajectory_id=2 * pair_id, video_url=f"/media/{pair_id}/a.mp4?sig=x"),
        right=PairSide(trajectory_id=2 * pair_id + 1, video_url=f"/media/{pair_id}/b.mp4?sig=x"),
        lease_expires_at=datetime.now(UTC) + timedelta(minutes=10),
    )


@app.post("/api/v1/labels", response_model=LabelPublic, status_code=status.HTTP_201_CREATED)
def add_label(body: LabelCreate, user_id: Annotated[int, Depends(caller)]) -> LabelPublic:
    return LabelPublic(
        id=next(ids),
        pair_id=body.pair_id,
        choice=body.choice,
        client_token=body.client_token,
        left_trajectory_id=1,
        preferred_trajectory_id=1,
        watch_ms=body.watch_ms,
        tags=list(body.tags),
        created_at=datetime.now(UTC),
    )
