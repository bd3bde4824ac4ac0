"""The dashboard's images and labeler throughput, beside the iteration report (admin only).

Plots are rendered on request from the rows (``server/services/plots.py``). Each carries an ETag
computed from its data before rendering, and ``Cache-Control: private, no-cache``: a browser asks
again every time, and gets a 304 without any rendering while the data has not changed; a new
client gets the PNG last rendered for that ETag.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Request, status
from fastapi.responses import Response

from server.api.deps import AdminDep, ArtifactStoreDep, SessionDep
from server.schemas.errors import error_responses
from server.schemas.ids import PathId
from server.services import dashboard, plots
from server.services.errors import NotFound
from server.services.reports import iteration_report

router = APIRouter(prefix="/api/v1/reports", tags=["reports"], responses=error_responses(401, 403))

CACHE_CONTROL = "private, no-cache"
PNG_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}}, "description": "A PNG image."},
    304: {"description": "Not modified: the data behind the image is unchanged (If-None-Match)."},
    **error_responses(
        404, 422, descriptions={404: "Unknown iteration, or nothing to plot yet (the detail says which)."}
    ),
}


def _quoted(tag: str) -> str:
    return f'"{tag}"'


RENDERED_KEPT = 32
_cache_lock = threading.Lock()


def _rendered(request: Request) -> OrderedDict[str, bytes]:
    """The app's last PNGs by ETag (on ``app.state``: one cache per app, so per database): a second
    tab, or a reload, does not render again."""
    with _cache_lock:
        cache = getattr(request.app.state, "rendered_plots", None)
        if cache is None:
            cache = request.app.state.rendered_plots = OrderedDict()
        return cache


def _png(request: Request, etag: str, render: Callable[[], bytes]) -> Response:
    headers = {"ETag": _quoted(etag), "Cache-Control": CACHE_CONTROL}
    sent = {t.strip().removeprefix("W/") for t in request.headers.get("if-none-match", "").split(",")}
    if _quoted(etag) in sent or "*" in sent:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    cache = _rendered(request)
    with _cache_lock:
        body = cache.get(etag)
    if body is None:
        try:
            body = render()
        except plots.NoData as exc:
            raise NotFound(str(exc)) from exc
        with _cache_lock:
            cache[etag] = body
            while len(cache) > RENDERED_KEPT:
                cache.popitem(last=False)
    return Response(body, media_type="image/png", headers=headers)


@router.get(
    "/{iteration_id}/throughput", response_model=dashboard.Throughput, responses=error_responses(404, 422)
)
def labeler_throughput(iteration_id: PathId, session: SessionDep, _admin: AdminDep):
    """Labels on the iteration's train and eval batches: in the last hour, and per labeler (labels,
    last hour, labels per hour of labeling)."""
    return dashboard.throughput(session, iteration_id)


@router.get("/{iteration_id}/plots/learning_curves.png", response_class=Response, responses=PNG_RESPONSES)
def learning_curves_plot(iteration_id: PathId, request: Request, session: SessionDep, _admin: AdminDep):
    """Task reward, success rate and r_HF per PPO iteration: one column per task, one line per
    policy coloured by kind; a fine-tuning run continues after its parent's (dashed) curve."""
    etag = dashboard.learning_curves_etag(session, iteration_id)
    if etag is None:
        raise NotFound(f"iteration {iteration_id} has no training metrics yet")

    def render() -> bytes:
        tasks, curves = dashboard.learning_curves(session, iteration_id)
        return plots.learning_curves_png(curves, tasks)

    return _png(request, etag, render)


@router.get("/{iteration_id}/plots/consistency.png", response_class=Response, responses=PNG_RESPONSES)
def consistency_plot(iteration_id: PathId, request: Request, session: SessionDep, _admin: AdminDep):
    """c_HF against the RM score, one point per policy (colour: task, marker: kind), Pearson's r in
    the title; 404 until the evaluation has been analysed."""
    points = dashboard.consistency_points(iteration_report(session, iteration_id).consistency)
    etag = dashboard.consistency_etag(points)
    if etag is None:
        raise NotFound(
            f"iteration {iteration_id} has no consistency points yet: the evaluation has not been analysed"
        )
    return _png(request, etag, lambda: plots.consistency_png(points))


@router.get("/{iteration_id}/plots/tsne/{task}.png", response_class=Response, responses=PNG_RESPONSES)
def tsne_plot(
    iteration_id: PathId,
    task: str,
    request: Request,
    session: SessionDep,
    store: ArtifactStoreDep,
    _admin: AdminDep,
):
    """The worker's t-SNE of the task's trajectories (both kinds, coloured by policy), from the
    artifact store."""
    report = iteration_report(session, iteration_id)
    relative = next((row.tsne_path for row in report.diversity if row.task == task and row.tsne_path), None)
    if relative is None or not store.exists(relative):
        raise NotFound(
            f"iteration {iteration_id} has no t-SNE plot of {task} yet: evaluate and analyse it first"
        )
    path = store.path(relative)
    stat = path.stat()
    etag = hashlib.sha256(f"tsne:{relative}:{stat.st_mtime_ns}:{stat.st_size}".encode()).hexdigest()[:20]
    return _png(request, etag, path.read_bytes)
