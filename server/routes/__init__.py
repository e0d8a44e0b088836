"""HTTP and WebSocket routes; each module is thin (parse, one service call, respond)."""

from __future__ import annotations

from fastapi import Request

from server.services import RunService


async def get_service(request: Request) -> RunService:
    """The app's run service (built by :func:`server.app.create_app`).

    ``async`` so FastAPI resolves it on the event loop instead of a worker-thread round trip.
    """
    service: RunService = request.app.state.service
    return service


__all__ = ["get_service"]
