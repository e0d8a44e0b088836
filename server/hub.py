"""Streaming hub: fans decimated samples and events of active runs out to WebSocket clients.

Producers (worker-result threads, live loops) call the thread-safe ``publish_*`` methods;
everything else happens on the event loop.  A ticker flushes each run's pending samples
as one frame at most ``stream_max_frame_rate_hz`` times a second.  Each client has a
bounded queue that drops its oldest message when full and drops frames older than
``stream_max_frame_age_s`` unsent, so a slow client never stalls the simulation or the
other clients; its ``dropped`` counter travels in every frame.  The hub also keeps the
decimated history of each active run, so late clients can backfill over REST.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.decimate import minmax_decimate
from server.stream_messages import message

#: At most this many points per channel in one frame (a burst from an unpaced job is re-decimated).
MAX_FRAME_POINTS = 1000


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


def _finite_list(v: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(x) else float(x) for x in v] if not np.all(np.isfinite(v)) else v.tolist()


@dataclass(eq=False)
class Subscriber:
    """One client's bounded outbox."""

    max_len: int
    max_age_s: float
    channels: tuple[str, ...] | None = None
    queue: deque[tuple[float, str, str]] = field(default_factory=deque)
    dropped: int = 0
    closed: bool = False
    wake: asyncio.Event = field(default_factory=asyncio.Event)

    def put(self, kind: str, body: str) -> None:
        if self.closed:
            return
        if len(self.queue) >= self.max_len:
            self.queue.popleft()
            self.dropped += 1
        self.queue.append((time.monotonic(), kind, body))
        self.wake.set()

    async def get(self) -> str | None:
        """The next message as JSON text, or ``None`` once closed and drained."""
        while True:
            now = time.monotonic()
            while self.queue:
                born, kind, body = self.queue.popleft()
                if kind == "frame" and now - born > self.max_age_s and self.queue:
                    self.dropped += 1
                    continue
                if kind == "frame":
                    return body.replace('"dropped":0', f'"dropped":{self.dropped}', 1)
                return body
            if self.closed:
                return None
            self.wake.clear()
            await self.wake.wait()

    def close(self) -> None:
        self.closed = True
        self.wake.set()


@dataclass
class RunStream:
    """State of one active run in the hub."""

    run_id: str
    status: str = "queued"
    progress: float = 0.0
    seq: int = 0
    pending: list[dict[str, np.ndarray]] = field(default_factory=list)
    history: list[dict[str, np.ndarray]] = field(default_factory=list)
    subscribers: set[Subscriber] = field(default_factory=set)
    end_status: str | None = None
    history_lock: threading.Lock = field(default_factory=threading.Lock)


class StreamHub:
    """Per-run fan-out of frames, events and the end message."""

    def __init__(self, *, frame_rate_hz: float, queue_frames: int, max_age_s: float) -> None:
        self.frame_period_s = 1.0 / frame_rate_hz
        self.queue_frames = queue_frames
        self.max_age_s = max_age_s
        self._streams: dict[str, RunStream] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None

    # --- lifecycle (event loop) -------------------------------------------------------
    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._task = asyncio.create_task(self._ticker(), name="stream-hub")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for s in list(self._streams.values()):
            for sub in s.subscribers:
                sub.close()

    def _call(self, fn: Any, *args: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            if _running_loop() is loop:
                fn(*args)
            else:
                loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # loop closing during shutdown
            pass

    # --- producers (any thread) ---------------------------------------------------------
    def open(self, run_id: str) -> None:
        """Start accepting subscribers for a run (at creation, so early clients miss nothing)."""
        self._call(self._open, run_id)

    def publish_samples(self, run_id: str, block: dict[str, np.ndarray]) -> None:
        """Append a decimated block (named columns incl. ``time_s``)."""
        self._call(self._samples, run_id, block)

    def publish_status(self, run_id: str, status: str, progress: float) -> None:
        self._call(self._status, run_id, status, progress)

    def publish_event(self, run_id: str, event: dict[str, Any]) -> None:
        self._call(self._event, run_id, event)

    def publish_end(self, run_id: str, status: str) -> None:
        """Flush pending samples, send ``end`` and forget the run."""
        self._call(self._end, run_id, status)

    # --- consumers (event loop) ---------------------------------------------------------
    def subscribe(self, run_id: str, channels: tuple[str, ...] | None = None) -> Subscriber | None:
        """A new client's outbox, or ``None`` if the run is not active."""
        stream = self._streams.get(run_id)
        if stream is None:
            return None
        sub = Subscriber(self.queue_frames, self.max_age_s, channels)
        stream.subscribers.add(sub)
        return sub

    def unsubscribe(self, run_id: str, sub: Subscriber) -> None:
        sub.close()
        stream = self._streams.get(run_id)
        if stream is not None:
            stream.subscribers.discard(sub)

    def history(self, run_id: str) -> dict[str, np.ndarray] | None:
        """Decimated samples of an active run so far (thread-safe), or ``None``."""
        stream = self._streams.get(run_id)
        if stream is None:
            return None
        with stream.history_lock:
            blocks = list(stream.history)
        if not blocks:
            return {}
        names = blocks[0].keys()
        return {n: np.concatenate([b[n] for b in blocks]) for n in names}

    # --- internals (event loop) ---------------------------------------------------------
    def _open(self, run_id: str) -> None:
        self._streams.setdefault(run_id, RunStream(run_id))

    def _samples(self, run_id: str, block: dict[str, np.ndarray]) -> None:
        stream = self._streams.get(run_id)
        if stream is None or "time_s" not in block or not len(block["time_s"]):
            return
        stream.pending.append(block)
        with stream.history_lock:
            stream.history.append(block)

    def _status(self, run_id: str, status: str, progress: float) -> None:
        stream = self._streams.get(run_id)
        if stream is not None:
            stream.status, stream.progress = status, progress

    def _event(self, run_id: str, event: dict[str, Any]) -> None:
        stream = self._streams.get(run_id)
        if stream is None:
            return
        self._flush(stream)  # samples before the event go out first
        body = _dumps(message("event", **jsonable(event)))
        for sub in stream.subscribers:
            sub.put("event", body)

    def _end(self, run_id: str, status: str) -> None:
        stream = self._streams.pop(run_id, None)
        if stream is None:
            return
        stream.status = status
        self._flush(stream)
        body = _dumps(message("end", status=status))
        for sub in stream.subscribers:
            sub.put("end", body)
            sub.close()

    def _flush(self, stream: RunStream) -> None:
        if not stream.pending:
            return
        blocks, stream.pending = stream.pending, []
        if not stream.subscribers:
            return
        names = list(blocks[0].keys())
        cols = {n: np.concatenate([b[n] for b in blocks if n in b]) for n in names}
        t = cols.pop("time_s")
        if len(t) > MAX_FRAME_POINTS:
            t, cols = minmax_decimate(t, cols, MAX_FRAME_POINTS)
        stream.seq += 1
        head = message("frame", seq=stream.seq, dropped=0, status=stream.status, progress=stream.progress)
        t_json = _dumps(_finite_list(t))
        col_json = {n: _dumps(_finite_list(v)) for n, v in cols.items()}
        bodies: dict[tuple[str, ...] | None, str] = {}
        for sub in stream.subscribers:
            key = sub.channels
            if key not in bodies:
                chosen = col_json if key is None else {n: col_json[n] for n in key if n in col_json}
                chans = ",".join(f'"{n}":{v}' for n, v in chosen.items())
                bodies[key] = _dumps(head)[:-1] + f',"t":{t_json},"channels":{{{chans}}}}}'
            sub.put("frame", bodies[key])

    async def _ticker(self) -> None:
        # on an absolute schedule: sleep(period) after the flush work would drift below the frame rate
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            next_t += self.frame_period_s
            now = loop.time()
            if next_t < now - self.frame_period_s:  # after a stall, skip missed ticks rather than burst
                next_t = now
            await asyncio.sleep(max(0.0, next_t - now))
            for stream in list(self._streams.values()):
                self._flush(stream)


def _running_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


def jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
