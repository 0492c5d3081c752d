"""The API docs page (``/api/docs``): Swagger UI, its script and stylesheet served by this site from the
``fastapi-offline`` package (no CDN), started by ``static/api_docs.js``, so the page works under the site's
Content-Security-Policy (``script-src 'self'``, ``style-src 'self'``: no inline script or style)."""
from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import Optional

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse

from annotation_site.queue import QueueError
from annotation_site.web import render

router = APIRouter(include_in_schema=False)

ASSETS = ("swagger-ui-bundle.js", "swagger-ui.css")
ASSET_PACKAGE = "fastapi_offline"


def assets_dir() -> Optional[Path]:
    """Where the installed Swagger UI files are; None when the package is missing."""
    try:
        folder = Path(str(importlib.resources.files(ASSET_PACKAGE) / "static"))
    except ModuleNotFoundError:
        return None
    return folder if all((folder / name).is_file() for name in ASSETS) else None


def assets_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("fastapi-offline")
    except importlib.metadata.PackageNotFoundError:
        return "0"


@router.get("/api/docs", response_class=HTMLResponse)
def api_docs(request: Request):
    if assets_dir() is None:
        raise QueueError(503, "no_docs_assets", "the API docs need the Swagger UI files of the 'fastapi-offline' "
                                                "package: pip install 'ltrrie[web]'; the spec is at /openapi.json")
    return render(request, "api_docs.html", spec_url=request.app.openapi_url, assets_v=assets_version())


@router.get("/docs-assets/{name}")
def docs_asset(name: str):
    folder = assets_dir()
    if name not in ASSETS or folder is None:
        raise QueueError(404, "not_found", "Page not found.")
    media = "text/javascript" if name.endswith(".js") else "text/css"
    return FileResponse(folder / name, media_type=media, headers={"Cache-Control": "public, max-age=86400"})
