"""HTTP and WebSocket routes; each module is thin (parse, one service call, respond)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Request

from server.errors import Unprocessable
from server.services import RunService


async def get_service(request: Request) -> RunService:
    """The app's run service (built by :func:`server.app.create_app`).

    ``async`` so FastAPI resolves it on the event loop instead of a worker-thread round trip.
    """
    service: RunService = request.app.state.service
    return service


async def json_document(request: Request) -> Any:
    """The request body as a JSON document; an empty or malformed body is a 422 naming ``<body>``."""
    raw = await request.body()
    if not raw.strip():
        raise Unprocessable('the body is empty; send a run document, e.g. {"kind": "bench", "duration_s": 5}', field="<body>")
    try:
        return json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Unprocessable(f"the body is not valid JSON: {exc}", field="<body>") from exc
    except RecursionError as exc:
        raise Unprocessable("the body nests JSON too deeply", field="<body>") from exc


__all__ = ["get_service", "json_document"]
