"""HTML pages: login, the labeling page and the admin dashboard (templates and JS from frontend/)."""

from __future__ import annotations

import html
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Form, Request, status
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates

from server.api.deps import SESSION_COOKIE, ArtifactStoreDep, OptionalUser, SessionDep, SettingsDep
from server.db.models import Role
from server.repositories.users import Principal
from server.schemas.ids import PathId
from server.schemas.iterations import PHASES
from server.security import create_access_token
from server.services import dashboard
from server.services import iterations as iterations_service
from server.services.errors import NotFound, Throttled
from server.services.quality import label_quality
from server.services.reports import iteration_report
from server.services.users import login

TEMPLATES = Jinja2Templates(directory=Path(__file__).resolve().parents[3] / "frontend" / "templates")

router = APIRouter(include_in_schema=False)


@router.get("/")
def root(user: OptionalUser) -> Response:
    return RedirectResponse("/label" if user else "/login", status_code=status.HTTP_303_SEE_OTHER)


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, user: OptionalUser, next: str = "/label"):
    if user is not None:
        return RedirectResponse(_safe_next(next), status_code=status.HTTP_303_SEE_OTHER)
    return TEMPLATES.TemplateResponse(request, "login.html", {"error": None, "next": _safe_next(next)})


@router.post("/login", response_class=HTMLResponse)
def login_submit(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    username: Annotated[str, Form()],
    password: Annotated[str, Form()],
    next: Annotated[str, Form()] = "/label",
):
    try:
        user = login(session, settings, username, password, request.client.host if request.client else None)
    except Throttled as exc:
        return TEMPLATES.TemplateResponse(
            request,
            "login.html",
            {"error": f"Too many failed logins. Try again in {exc.retry_after} s.", "next": _safe_next(next)},
            status_code=status.HTTP_429_TOO_MANY_REQUESTS,
            headers={"Retry-After": str(exc.retry_after)},
        )
    if user is None:
        return TEMPLATES.TemplateResponse(
            request,
            "login.html",
            {"error": "Wrong username or password.", "next": _safe_next(next), "username": username},
            status_code=status.HTTP_401_UNAUTHORIZED,
        )
    token, _ = create_access_token(user.id, settings.secret_key, settings.access_token_minutes)
    response = RedirectResponse(_safe_next(next), status_code=status.HTTP_303_SEE_OTHER)
    response.set_cookie(
        SESSION_COOKIE,
        token,
        max_age=settings.access_token_minutes * 60,
        httponly=True,
        samesite="strict",
        secure=settings.environment == "production",
    )
    return response


@router.post("/logout")
def logout() -> Response:
    response = RedirectResponse("/login", status_code=status.HTTP_303_SEE_OTHER)
    response.delete_cookie(SESSION_COOKIE)
    return response


@router.get("/label", response_class=HTMLResponse)
def label_page(request: Request, user: OptionalUser, settings: SettingsDep):
    if user is None:
        return RedirectResponse("/login?next=/label", status_code=status.HTTP_303_SEE_OTHER)
    return TEMPLATES.TemplateResponse(
        request,
        "label.html",
        {
            "user": user,
            "is_admin": user.role == Role.admin,
            "config": {"requireFullView": settings.require_full_view, "leaseSeconds": settings.lease_seconds},
        },
    )


def _safe_next(target: str) -> str:
    # Only local paths: an open redirect after login would hand the session to another site.
    return target if target.startswith("/") and not target.startswith("//") else "/label"


def _admin_page(
    request: Request, user: Principal | None, template: str, context: Callable[[], dict[str, object]]
) -> Response:
    """Admin pages: log in first (back here afterwards); labelers get 403. The context is built only
    once the user is let in."""
    if user is None:
        return RedirectResponse(f"/login?next={request.url.path}", status_code=status.HTTP_303_SEE_OTHER)
    if user.role != Role.admin:
        return HTMLResponse("<h1>403</h1><p>Admins only.</p>", status_code=status.HTTP_403_FORBIDDEN)
    try:
        values = context()
    except NotFound as exc:
        body = f'<h1>404</h1><p>{html.escape(exc.message)}.</p><p><a href="/admin">Iterations</a></p>'
        return HTMLResponse(body, status_code=status.HTTP_404_NOT_FOUND)
    return TEMPLATES.TemplateResponse(request, template, {"user": user, **values})


@router.get("/admin", response_class=HTMLResponse)
def iterations_page(request: Request, user: OptionalUser, session: SessionDep):
    def context() -> dict[str, object]:
        listed = iterations_service.listed(session)
        return {
            "iterations": listed,
            "phases": PHASES[:-1],
            "summaries": dashboard.summaries(session, listed),
        }

    return _admin_page(request, user, "admin.html", context)


@router.get("/admin/iterations/{iteration_id}", response_class=HTMLResponse)
def iteration_page(
    request: Request, iteration_id: PathId, user: OptionalUser, session: SessionDep, store: ArtifactStoreDep
):
    """One iteration: live phase progress and jobs, labels and throughput, the RM, learning curves
    and the report (preference, success, consistency, diversity and t-SNE)."""

    def context() -> dict[str, object]:
        detail = iterations_service.detail(session, iteration_id)
        report = iteration_report(session, iteration_id)
        tsne = {}
        for row in report.diversity:
            if row.tsne_path and row.task not in tsne and store.exists(row.tsne_path):
                tsne[row.task] = store.path(row.tsne_path).stat().st_mtime_ns  # a new file, a new URL
        return {
            "it": detail,
            "report": report,
            "throughput": dashboard.throughput(session, iteration_id),
            "curves_etag": dashboard.learning_curves_etag(session, iteration_id),
            "consistency_etag": dashboard.consistency_etag(dashboard.consistency_points(report.consistency)),
            "tsne": tsne,
        }

    return _admin_page(request, user, "admin_iteration.html", context)


@router.get("/admin/labelers", response_class=HTMLResponse)
def labelers_page(request: Request, user: OptionalUser, session: SessionDep):
    return _admin_page(request, user, "admin_labelers.html", lambda: {"report": label_quality(session)})
