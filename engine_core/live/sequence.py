"""Test sequences: steps of set-points, settle conditions, dwells and stationary points.

A :class:`SequenceRunner` drives a :class:`~engine_core.live.session.LiveSession`.  Each
step's demands take effect on an exact sample (the runner never advances past a step
boundary), so the same steps give the same samples whether the session is advanced in
the live loop's ticks or in one batch call: a live sequence and a batch ``sequence`` run
of the same document and seed agree bit for bit.  A paused session holds the step's
timers; a trip or e-stop aborts the sequence (the session goes to its safe state).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from engine_core.config import SequenceConfig, SequenceStep
from engine_core.errors import ConfigError
from engine_core.live.limits import run_lengths
from engine_core.live.session import LiveSession
from engine_core.plant import layout as L

SequenceState = Literal["running", "completed", "aborted", "failed"]


@dataclass(frozen=True)
class StationaryPoint:
    """Mean and standard deviation of every channel over the last ``record_s`` of a step's dwell."""

    step: int
    label: str
    t0_s: float
    t1_s: float
    mean: dict[str, float]
    std: dict[str, float]


@dataclass(frozen=True)
class SkippedStep:
    """A step the operator ended early: which (from 1), its label, when it ended [s] and who skipped it."""

    step: int
    label: str
    time_s: float
    by: str


@dataclass
class SequenceRunner:
    """Runs a sequence's steps on a session; advance it like the session itself.

    Once the sequence has completed or failed, :meth:`advance` simulates nothing more: the
    caller ends the session or hands it back to the operator.
    """

    session: LiveSession
    steps: list[SequenceStep]
    index: int = -1
    phase: Literal["start", "settle", "dwell"] = "start"
    state: SequenceState = "running"
    reason: str = ""
    points: list[StationaryPoint] = field(default_factory=list)
    skipped: list[SkippedStep] = field(default_factory=list)
    _phase_end: int = 0
    _settle_run: int = 0
    _skip_by: str | None = None

    @property
    def dt_s(self) -> float:
        """The session's sample period [s]."""
        return self.session.bench.dt_s

    def skip(self, *, by: str = "operator") -> None:
        """End the present step now (no stationary point) and go on with the next; listed in :attr:`skipped`."""
        self._skip_by = by

    def abort(self, reason: str) -> None:
        """Abort a running sequence with ``reason``, recorded as a ``sequence`` event."""
        if self.state == "running":
            self.state, self.reason = "aborted", reason
            self.session.events.append(
                {"time_s": self.session.time_s, "kind": "sequence", "message": f"sequence aborted: {reason}"}
            )

    def advance(self, n_steps: int) -> np.ndarray:
        """Simulate up to ``n_steps`` samples, applying steps on their exact samples."""
        out: list[np.ndarray] = []
        s = self.session
        remaining = n_steps
        while remaining > 0 and s.state != "ended" and self.state not in ("completed", "failed"):
            if self.state == "running" and s.state not in ("running", "paused"):
                self.abort(f"the session went to {s.state} ({s.safe_detail or s.reason})")
            if self.state != "running" or s.state == "paused":
                rows = s.advance(remaining)  # a paused (or finished) sequence: the bench holds its demand
                if s.state == "paused":
                    self._phase_end += len(rows)  # the step's clock stops while paused
                out.append(rows)
                if not len(rows):
                    break
                remaining -= len(rows)
                continue
            if self._skip_by is not None:
                by, self._skip_by = self._skip_by, None
                if 0 <= self.index < len(self.steps):
                    label = self.steps[self.index].label
                    self.skipped.append(SkippedStep(self.index + 1, label, s.time_s, by))
                    s.events.append(
                        {
                            "time_s": s.time_s,
                            "kind": "sequence",
                            "by": by,
                            "message": f"step {self.index + 1}{' ' + label if label else ''} skipped by {by}",
                        }
                    )
                self.phase = "start"
            if self.phase == "start" and not self._next_step():
                continue
            n = min(remaining, self._phase_end - s.step)
            if self.phase == "settle":
                # the hold cannot complete sooner: it then completes on a chunk's last sample, exactly
                n = min(n, max(1, self._settle_need() - self._settle_run))
            if n <= 0:
                self._end_phase(np.empty((0, L.N_CHANNELS)))
                continue
            rows = s.advance(n)
            out.append(rows)
            remaining -= len(rows)
            if not len(rows):
                break
            self._end_phase(rows)
        return np.concatenate(out) if out else np.empty((0, L.N_CHANNELS))

    def _next_step(self) -> bool:
        s = self.session
        self.index += 1
        if self.index >= len(self.steps):
            n, skipped = len(self.steps), len(self.skipped)
            done = f"{n} steps completed" if not skipped else f"{n - skipped} of {n} steps completed, {skipped} skipped"
            self.state, self.reason = "completed", done
            s.events.append({"time_s": s.time_s, "kind": "sequence", "message": f"sequence completed: {self.reason}"})
            return False
        step = self.steps[self.index]
        if step.ramps is not None:
            s.set_ramps(step.ramps, by="sequence")
        args: dict[str, Any] = {"dyno_mode": step.dyno_mode, "engine_mode": step.engine_mode}
        for name in ("setpoint_rpm", "load_torque_nm", "throttle_deg", "engine_torque_nm"):
            if getattr(step, name) is not None:
                args[name] = getattr(step, name)
        try:
            s.command(by="sequence", confirm=True, **args)  # the sequence document, started deliberately, is the confirmation
        except ConfigError as exc:  # a step outside the allowed ranges here: the bench keeps the demand it has
            self.abort(f"step {self.index + 1}{' ' + step.label if step.label else ''} refused: {exc}")
            return False
        s.events.append(
            {"time_s": s.time_s, "kind": "sequence", "message": f"step {self.index + 1}/{len(self.steps)} {step.label}".strip()}
        )
        if step.settle is not None:
            self.phase, self._settle_run = "settle", 0
            self._phase_end = s.step + round(step.settle.timeout_s / self.dt_s)
        else:
            self._start_dwell()
        return True

    def _settle_need(self) -> int:
        settle = self.steps[self.index].settle
        return max(1, round(settle.hold_s / self.dt_s)) if settle is not None else 1

    def _start_dwell(self) -> None:
        self.phase = "dwell"
        self._phase_end = self.session.step + round(self.steps[self.index].dwell_s / self.dt_s)

    def _end_phase(self, rows: np.ndarray) -> None:
        s, step = self.session, self.steps[self.index]
        if self.phase == "settle":
            assert step.settle is not None
            need = self._settle_need()
            inside = np.abs(rows[:, L.O_SPEED] - s.demand.setpoint_rpm) <= step.settle.band_rpm
            runs = run_lengths(inside, self._settle_run)
            self._settle_run = int(runs[-1]) if len(runs) else self._settle_run
            if self._settle_run >= need:
                self._start_dwell()
            elif s.step >= self._phase_end:
                self.state = "failed"
                self.reason = (
                    f"step {self.index + 1}: speed not within ±{step.settle.band_rpm:g} rpm of {s.demand.setpoint_rpm:g} rpm "
                    f"for {step.settle.hold_s:g} s within the {step.settle.timeout_s:g} s timeout"
                )
                s.events.append({"time_s": s.time_s, "kind": "sequence", "message": f"sequence failed: {self.reason}"})
        elif self.phase == "dwell" and s.step >= self._phase_end:
            if step.record_s > 0:
                n = round(step.record_s / self.dt_s)
                window = s.rows()[-n:]
                self.points.append(
                    StationaryPoint(
                        self.index + 1,
                        step.label,
                        float(window[0, L.O_TIME]),
                        float(window[-1, L.O_TIME]),
                        {
                            name: float(window[:, k].mean())
                            for k, (name, _) in enumerate(L.CHANNELS)
                            if name not in ("time_s", "flags")
                        },
                        {
                            name: float(window[:, k].std())
                            for k, (name, _) in enumerate(L.CHANNELS)
                            if name not in ("time_s", "flags")
                        },
                    )
                )
            self.phase = "start"


def run_sequence(
    config: SequenceConfig,
    *,
    progress: Callable[[float, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> tuple[LiveSession, SequenceRunner]:
    """Run a sequence to its end, unpaced; the session is ended afterwards (operator stop).

    ``progress`` gets the share of steps begun and the present step after every 10 s simulated;
    ``should_cancel``, polled as often, ends the session as cancelled.
    """
    session = LiveSession.start(config, by="sequence")
    runner = SequenceRunner(session, list(config.sequence))
    while runner.state == "running" and session.state != "ended":
        if should_cancel is not None and should_cancel():
            session.stop("cancel", by="request")
            break
        if not len(runner.advance(10_000)):
            break
        if progress is not None:
            n = len(runner.steps)
            step = min(runner.index + 1, n)
            progress(min(runner.index / n, 1.0) if n else 1.0, f"step {step} of {n}, {session.time_s:.0f} s simulated")
    if runner.state == "completed":
        session.complete(runner.reason)
    elif session.state != "ended":
        session.stop("operator", by="sequence")
    return session, runner
