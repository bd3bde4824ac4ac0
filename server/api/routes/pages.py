"""HTML pages: login and the labeling page (templates and JS from frontend/)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Form, Request, status
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates

from server.api.deps import SESSION_COOKIE, OptionalUser, SessionDep, SettingsDep
from server.db.models import Role, User
from server.schemas.iterations import PHASES
from server.security import create_access_token
from server.services import iterations as iterations_service
from server.services.quality import label_quality
from server.services.users import authenticate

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
    user = authenticate(session, username, password)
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


def _admin_page(request: Request, user: User | None, template: str, context: dict[str, object]) -> Response:
    """Admin pages: log in first (back here afterwards); labelers get 403."""
    if user is None:
        return RedirectResponse(f"/login?next={request.url.path}", status_code=status.HTTP_303_SEE_OTHER)
    if user.role != Role.admin:
        return HTMLResponse("<h1>403</h1><p>Admins only.</p>", status_code=status.HTTP_403_FORBIDDEN)
    return TEMPLATES.TemplateResponse(request, template, {"user": user, **context})


@router.get("/admin", response_class=HTMLResponse)
def iterations_page(request: Request, user: OptionalUser, session: SessionDep):
    context = {"iterations": iterations_service.listed(session), "phases": PHASES[:-1]}
    return _admin_page(request, user, "admin.html", context)


@router.get("/admin/labelers", response_class=HTMLResponse)
def labelers_page(request: Request, user: OptionalUser, session: SessionDep):
    return _admin_page(request, user, "admin_labelers.html", {"report": label_quality(session)})
