"""The web UI: ``web/`` static files at ``/``, versioned plotly.js and the favicon."""

from __future__ import annotations

import functools
import importlib.resources
import struct
from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles

from server.errors import NotFound
from server.permissions import public

router = APIRouter(include_in_schema=False)
LONG_CACHE = "public, max-age=31536000, immutable"


@functools.cache
def plotly_js() -> tuple[str, Path]:
    """plotly.js version and the path of the bundle shipped in the pip ``plotly`` package."""
    import plotly
    from plotly.offline import get_plotlyjs_version

    return get_plotlyjs_version(), Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def plotly_url() -> str:
    return f"/vendor/plotly-{plotly_js()[0]}.min.js"


def web_dir() -> Path:
    return Path(str(importlib.resources.files("web")))


@functools.cache
def _default_icon() -> bytes:
    """A 16×16 32-bit ICO (a dark-blue square), so browsers never log a missing favicon."""
    w = h = 16
    pixels = bytes((0x80, 0x40, 0x10, 0xFF)) * (w * h)  # BGRA
    mask = bytes(4 * h)
    header = struct.pack("<IiiHHIIiiII", 40, w, 2 * h, 1, 32, 0, len(pixels) + len(mask), 0, 0, 0, 0)
    image = header + pixels + mask
    return struct.pack("<HHH", 0, 1, 1) + struct.pack("<BBBBHHII", w, h, 0, 0, 1, 32, len(image), 22) + image


@router.api_route("/favicon.ico", methods=["GET", "HEAD"], dependencies=[public()])
def favicon() -> Response:
    path = web_dir() / "favicon.ico"
    if path.is_file():
        return FileResponse(path, media_type="image/x-icon", headers={"Cache-Control": "public, max-age=86400"})
    return Response(_default_icon(), media_type="image/x-icon", headers={"Cache-Control": "public, max-age=86400"})


@router.api_route("/vendor/plotly-{version}.min.js", methods=["GET", "HEAD"], dependencies=[public()])
def plotly_bundle(version: str) -> FileResponse:
    current, path = plotly_js()
    if version != current or not path.is_file():
        raise NotFound(f"plotly.js {version} is not served; use {plotly_url()}")
    return FileResponse(path, media_type="text/javascript", headers={"Cache-Control": LONG_CACHE})


def mount_web(app: FastAPI) -> None:
    """Serve ``web/`` at ``/`` (``index.html`` for ``/``); call after every API route is added."""
    app.mount("/", StaticFiles(directory=web_dir(), html=True, check_dir=False), name="web")
