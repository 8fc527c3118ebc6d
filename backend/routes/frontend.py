"""The dashboard: its built files, the read-only share page ``/s/{token}``, and the
single-page app's catch-all (which answers 404 or 405 for API paths no route took)."""

from fastapi import APIRouter, HTTPException, Request, Response
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.routing import APIRoute
from starlette.routing import Match

from backend.context import AppContext, Ctx, client_of
from backend.routes import API_ROUTERS

router = APIRouter(include_in_schema=False)


def allowed_methods(request: Request) -> set[str]:
    """Every method the API routes of this path take. (Starlette's own Allow names only
    the first route whose path matched, and GET and POST live on separate routes.) The API
    routers carry no prefix, so their own routes match the full path."""
    allowed: set[str] = set()
    scope = {**request.scope, "method": "__none__"}
    for route in (r for router in API_ROUTERS for r in router.routes):
        match, _ = route.matches(scope)
        if match is not Match.NONE and isinstance(route, APIRoute) and route.include_in_schema:
            allowed |= route.methods or set()
    return allowed


def _page(ctx: AppContext, status_code: int = 200) -> Response:
    """The dashboard's page. Browsers revalidate it every time (``no-cache``): a share
    link's page must not come from a cache once the link is revoked."""
    index = ctx.settings.frontend_dir / "index.html"
    if index.exists():
        return FileResponse(index, status_code=status_code, headers={"Cache-Control": "no-cache"})
    return HTMLResponse(
        "<!doctype html><title>swarmdeck</title><p>The dashboard is not built. "
        "<code>make serve</code> builds it; the API is at <a href='/docs'>/docs</a>.",
        status_code=503 if status_code == 200 else status_code,
    )


@router.get("/s/{token}")
def shared_page(token: str, request: Request, ctx: Ctx) -> Response:
    """The dashboard, opened read-only. An unknown, revoked or expired link is a 404 whose
    body is still the dashboard, which then says that the link does not work."""
    try:
        found = ctx.check_token(client_of(request), token) if len(token) <= 100 else None
    except HTTPException as error:
        return JSONResponse({"detail": error.detail}, status_code=429, headers=error.headers)
    if found is None or found.kind != "share":
        return _page(ctx, 404)
    return _page(ctx)


@router.get("/{path:path}")
def spa(path: str, request: Request, ctx: Ctx) -> Response:
    if path.startswith("api/"):
        allowed = allowed_methods(request)
        if allowed:
            raise HTTPException(405, "Method Not Allowed", {"Allow": ", ".join(sorted(allowed))})
        raise HTTPException(404, "no such API route")
    frontend_dir = ctx.settings.frontend_dir
    root = frontend_dir.resolve()
    try:
        candidate = (frontend_dir / path).resolve()
        inside = bool(path) and root in candidate.parents and candidate.is_file()
    except (ValueError, OSError):  # NUL bytes, names too long: not a file of ours
        inside = False
    if inside:
        return FileResponse(candidate)
    return _page(ctx)
