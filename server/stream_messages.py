"""The run stream's catalogue: every message type ``WS /api/runs/{id}/stream`` sends and every event kind.

The hub and the stream route build their messages through :func:`message`, which accepts only the
types listed here, and the OpenAPI description (:func:`describe`) is written from the same lists, so
what the server sends and what it documents cannot drift apart (a test checks a real stream too).
"""

from __future__ import annotations

from typing import Any, Literal, get_args

StreamMessageType = Literal["hello", "frame", "event", "end", "error"]

#: Each message type with its fields, as the OpenAPI description shows it.
STREAM_MESSAGES: dict[StreamMessageType, str] = {
    "hello": '`{"type": "hello", "run_id", "status", "units": {channel: unit}}` first;',
    "frame": '`{"type": "frame", "seq", "t": [s], "channels": {name: [values]}, "progress": 0-1, "status", "dropped"}` '
    "at up to `stream_max_frame_rate_hz`, decimated to `stream_sample_rate_hz` (see `GET /api/meta`); "
    "`dropped` counts frames a slow client missed;",
    "event": '`{"type": "event", "time_s", "kind", "message"}` (live events add `by`, the one who acted); '
    "`kind` is one of the event kinds below;",
    "end": '`{"type": "end", "status"}` last; a finished run sends `hello` and `end` at once;',
    "error": '`{"type": "error", "error": {"status", "code", "message", "field"}}`, then close code 4000 + status '
    "with the message as its reason (an unknown channel or query parameter: 4422, an unknown run: 4404, "
    "credentials revoked while the stream is open: 4401).",
}

#: Every ``kind`` an ``event`` message carries, with what it means.
STREAM_EVENT_KINDS: dict[str, str] = {
    "overspeed_warning": "measured speed above the overspeed warning threshold",
    "voltage_clamp": "dyno voltage at the bus limit",
    "current_clamp": "dyno current at its limit",
    "fuel_cut": "fuel cut (rev limiter or trip)",
    "trip": "a trip: throttle closed, fuel cut, the safe state",
    "emergency_stop": "an emergency stop (by whom in `by`)",
    "unattended_stop": "the session stopped because no client held the lease",
    "cancelled": "the session was cancelled",
    "command": "an operator command (the demand change in `message`)",
    "mode": "a change of the dyno/engine mode pair",
    "ramps": "the ramp rates were edited",
    "limit_change": "a test limit was edited",
    "alarm": "a staged limit's warning or trip fired",
    "acknowledge": "alarms were acknowledged",
    "state": "the session's state changed (running, paused, safe, ended, ...)",
    "engine_control": "the engine controller the session runs with (at its start)",
    "sequence": "a live sequence's step started, settled, recorded a point, completed or failed",
    "lease_takeover": "another client took the control lease",
    "alarm_cleared": "a clamp episode (current, voltage) ended: its alarm shows the clear time",
    "interlock_override": "a dyno unload under load was confirmed past the interlock (by whom in `by`)",
}


def message(type_: StreamMessageType, **fields: Any) -> dict[str, Any]:
    """A stream message of a catalogued type (``type`` first, then ``fields``)."""
    if type_ not in STREAM_MESSAGES:
        raise ValueError(f"stream message type {type_!r} is not in the catalogue ({', '.join(STREAM_MESSAGES)})")
    return {"type": type_, **fields}


def describe() -> str:
    """The streaming section of the OpenAPI description: every message type, then every event kind."""
    types = "\n".join(f"* {text}" for text in STREAM_MESSAGES.values())
    kinds = ", ".join(f"`{k}` ({v})" for k, v in STREAM_EVENT_KINDS.items())
    return f"{types}\n\nEvent kinds: {kinds}."


assert set(get_args(StreamMessageType)) == set(STREAM_MESSAGES)
