"""Interactive bench sessions (kind ``live``), run in-process and paced to wall-clock time.

Each session has its own thread that advances the simulator every ``live_tick_s`` by as
many 1 ms steps as wall time × ``realtime_factor`` calls for (catching up after a late
tick, never more than one second of simulated time at once).  The simulator and its
overspeed trip run in that loop, never in a client.  One client controls a session at a
time through a lease token that expires after ``live_lease_s`` unless renewed; others
watch the stream.  The emergency stop needs no lease.  A watchdog stops a session once no
client has held the lease for ``live_unattended_stop_s`` (a closed tab, a dead script),
so a bench is never left running with nobody in control.  Operator actions (commands,
e-stop, reset, limit and ramp edits, pause) are applied to the session under its lock at
once and take effect at the next simulated sample; the session's state machine refuses
what its state does not allow (409 naming ``state``).  At the end the full-resolution rows
are stored like any run, with the alarm list, the state transitions and the action log in
the summary.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any

from engine_core import (
    CHANNEL_INDEX,
    BenchSummary,
    CoastDownPendingError,
    IllegalTransitionError,
    InterlockError,
    LiveConfig,
    LiveSession,
    LiveSummary,
    RampRatesConfig,
    SequenceRunner,
    StagedLimitConfig,
    StateRefusedError,
    StopKind,
    UnloadInterlock,
    rows_to_channels,
    summarize_channels,
)
from server import live_schemas as LS
from server.db import Database, utcnow
from server.decimate import rate_decimate
from server.errors import Conflict
from server.hub import StreamHub, jsonable
from server.rig import RigLimits
from server.settings import Settings
from server.storage import file_sha256, write_signals

log = logging.getLogger(__name__)

#: Most simulated time advanced in one tick after a stall [s].
MAX_CATCH_UP_S = 1.0


@dataclass
class LiveRun:
    run_id: str
    session: LiveSession
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop_requested: threading.Event = field(default_factory=threading.Event)
    lease_token: str | None = None
    lease_expires: float = 0.0
    lease_holder: str | None = None  # the person holding the lease
    superseded: dict[str, str] = field(default_factory=dict)
    released: set[str] = field(
        default_factory=set
    )  # lease tokens given back (a repeated release of one is a no-op)  # a taken-over lease token -> what its holder is told
    thread: threading.Thread | None = None
    started_monotonic: float = 0.0
    attended_monotonic: float = 0.0  # last time a client held the lease (or the start)
    checkpoint: threading.Thread | None = None
    runner: SequenceRunner | None = None  # a sequence run live


class LiveManager:
    """Starts, paces, commands and ends live sessions."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self._runs: dict[str, LiveRun] = {}
        self._lock = threading.Lock()
        self.rig = RigLimits.from_settings(settings)

    def check_capacity(self) -> None:
        with self._lock:
            if len(self._runs) >= self.settings.max_live_sessions:
                raise Conflict(f"{self.settings.max_live_sessions} live sessions are already running; stop one first")

    def start(self, run_id: str, config: LiveConfig) -> None:
        """Start a session for a stored run (its row must already exist)."""
        self.check_capacity()
        session = LiveSession.start(config)  # outside the lock: designing the engine's controllers takes seconds
        session.interlock = UnloadInterlock(
            torque_nm=self.settings.live_unload_interlock_torque_nm, speed_rpm=self.settings.live_unload_interlock_speed_rpm
        )
        with self._lock:
            if len(self._runs) >= self.settings.max_live_sessions:
                raise Conflict(f"{self.settings.max_live_sessions} live sessions are already running; stop one first")
            run = LiveRun(run_id, session, runner=SequenceRunner(session, list(config.sequence)) if config.sequence else None)
            self._runs[run_id] = run
        started_at = utcnow()

        self.db.update_run(run_id, status="running", started_at=started_at)
        self.hub.publish_status(run_id, "running", 0.0)
        run.thread = threading.Thread(target=self._loop, args=(run,), name=f"live-{run_id[:8]}", daemon=True)
        run.thread.start()

    def count(self) -> int:
        with self._lock:
            return len(self._runs)

    def get(self, run_id: str) -> LiveRun | None:
        with self._lock:
            return self._runs.get(run_id)

    def _require(self, run_id: str) -> LiveRun:
        run = self.get(run_id)
        if run is None:
            raise Conflict("this run is not a running live session", field="id")
        return run

    # --- lease --------------------------------------------------------------------------
    def lease(self, run_id: str, token: str | None, holder: str = "local", *, takeover: bool = False) -> tuple[str, float]:
        """Take (or renew with the current ``token``) the control lease; returns token and expiry (monotonic).

        A lease held by someone else is taken only with ``takeover``: the session gets a
        ``lease_takeover`` event, and the previous holder's next request is told who took it.
        """
        run = self._require(run_id)
        now = time.monotonic()
        event = None
        with run.lock:
            held = run.lease_token is not None and run.lease_expires > now
            if held and token != run.lease_token:
                if token is not None and token in run.superseded and not takeover:
                    raise Conflict(run.superseded[token], field="X-Lease-Token")
                if not takeover:
                    raise Conflict(
                        f"{run.lease_holder or 'another client'} holds the control lease of this session; "
                        "take it over explicitly (takeover=true)",
                        field="X-Lease-Token",
                    )
                assert run.lease_token is not None
                run.superseded[run.lease_token] = f"control of this session was taken over by {holder}"
                event = {
                    "time_s": float(run.session.time_s),
                    "kind": "lease_takeover",
                    "message": f"{holder} took over control from {run.lease_holder or 'another client'}",
                    "holder": holder,
                    "previous": run.lease_holder,
                }
                run.session.events.append(event)  # the paced loop publishes it (once) with the session's other events
                run.lease_token = None
            # an expired lease renewed with its own token keeps that token: two renewals from one
            # console that cross (the page and its session bar) cannot lock each other out
            if run.lease_token is None or (not held and token != run.lease_token):
                run.lease_token = secrets.token_urlsafe(18)
                run.lease_holder = holder
            run.lease_expires = now + self.settings.live_lease_s
            result = run.lease_token, run.lease_expires
        if event is not None:
            run.stop_requested.set()  # wake the loop: it publishes the takeover now
        return result

    def release(self, run_id: str, token: str | None) -> None:
        """Give the lease back; idempotent: releasing a token already given back, or a lapsed lease's own, is a no-op."""
        run = self._require(run_id)
        with run.lock:
            lapsed = run.lease_token is None or run.lease_expires <= time.monotonic()
            if token is None and lapsed:
                return  # no lease is held: nothing to give back
            if token is not None and lapsed and (token in run.released or token == run.lease_token):
                run.released.add(token)
                run.lease_token, run.lease_expires, run.lease_holder = None, 0.0, None
                return
            self._check_lease(run, token)
            if token is not None:  # always, once _check_lease has passed
                run.released.add(token)
            run.lease_token, run.lease_expires, run.lease_holder = None, 0.0, None

    def _check_lease(self, run: LiveRun, token: str | None) -> None:
        if token is not None and token in run.superseded:
            raise Conflict(run.superseded[token], field="X-Lease-Token")
        if token is None:
            raise Conflict(
                "the X-Lease-Token header is missing; take the lease with POST /api/runs/{id}/lease and send its token",
                field="X-Lease-Token",
            )
        if run.lease_token is None or run.lease_expires <= time.monotonic():
            raise Conflict("no control lease is held; POST /api/runs/{id}/lease first", field="X-Lease-Token")
        if token != run.lease_token:
            raise Conflict("another client holds the control lease of this session", field="X-Lease-Token")

    # --- operator actions ---------------------------------------------------------------
    @contextmanager
    def _acting(self, run_id: str, token: str | None, *, lease: bool = True) -> Iterator[LiveSession]:
        """The session under its lock, after the lease check; a refused transition is a 409 on ``state``."""
        run = self._require(run_id)
        with run.lock:
            if lease:
                self._check_lease(run, token)
            try:
                yield run.session
            except CoastDownPendingError as exc:
                raise Conflict(str(exc), field="tail_remaining_s") from exc
            except InterlockError as exc:
                raise Conflict(str(exc), field="confirm") from exc
            except (IllegalTransitionError, StateRefusedError) as exc:
                raise Conflict(str(exc), field="state") from exc
        run.stop_requested.set()  # wake the loop: it publishes the new events now

    def command(
        self, run_id: str, token: str | None, *, by: str = "operator", confirm: bool = False, **demands: Any
    ) -> dict[str, Any]:
        """Apply operator demands (``by``: who, for the event log); returns the new demand.

        A command that would unload the dyno under load is a 409 naming ``confirm`` unless
        ``confirm`` is set (the session's :class:`~engine_core.UnloadInterlock`).
        """
        self.rig.check_command(demands.get("setpoint_rpm"))
        with self._acting(run_id, token) as session:
            demand = session.command(by=by, confirm=confirm, **{k: v for k, v in demands.items() if v is not None})
        return dict(vars(demand))

    def stop(self, run_id: str, token: str | None, how: StopKind, *, by: str = "operator") -> str:
        """End the session (``"emergency"``: the safe state first); a stop or a cancel needs the lease if one is held.

        Idempotent: an e-stop of a session already in its safe state, or a stop of one already ending,
        changes nothing.  Returns ``"e_stopped"``, ``"stopping"``, or an ended session's final status.
        """
        run = self._require(run_id)
        held = run.lease_token is not None and run.lease_expires > time.monotonic()
        if how == "emergency":
            with self._acting(run_id, token, lease=False) as session:
                if session.state == "ended":
                    return session.status  # ended already: its final status
                if session.state not in ("safe", "e_stopped"):  # already held safe: the e-stop has taken effect
                    session.emergency_stop(by=by)
            return "e_stopped"
        with self._acting(run_id, token, lease=how in ("operator", "cancel") and held) as session:
            if session.state == "ended":
                return session.status  # a repeated stop: the first has ended it
            session.stop(how, by=by)
        return "stopping"

    def reset(self, run_id: str, token: str | None, *, acknowledge: bool, by: str = "operator") -> None:
        with self._acting(run_id, token) as session:
            session.reset(by=by, acknowledge=acknowledge, at=utcnow().isoformat(timespec="seconds"))

    def acknowledge(self, run_id: str, token: str | None, *, by: str = "operator") -> int:
        with self._acting(run_id, token) as session:
            return len(session.acknowledge(by=by, at=utcnow().isoformat(timespec="seconds")))

    def pause(self, run_id: str, token: str | None, *, paused: bool, by: str = "operator") -> None:
        """Pause (hold) or resume a live sequence; idempotent: paused again, or resumed while running, changes nothing.

        A session without a sequence refuses both (409 on ``sequence``): it has nothing to hold or release.
        """
        run = self._require(run_id)
        if run.runner is None:
            raise Conflict(
                f"this session runs no sequence: {'pause' if paused else 'resume'} holds or releases a sequence's step "
                "and its dwell clock; a session without one holds its demand by itself (start it with a sequence to pause)",
                field="sequence",
            )
        with self._acting(run_id, token) as session:
            if session.state == ("paused" if paused else "running"):
                return
            (session.pause if paused else session.resume)(by=by)

    def set_limit(self, run_id: str, token: str | None, limit: StagedLimitConfig, *, by: str = "operator") -> None:
        """Edit a test limit live (the lease holder); it may not loosen the rig's."""
        self.rig.check_limit(limit)
        with self._acting(run_id, token) as session:
            session.set_limit(limit, by=by)

    def skip_step(self, run_id: str, token: str | None, *, by: str = "operator") -> None:
        """End the running sequence step now and go on with the next."""
        run = self._require(run_id)
        if run.runner is None or run.runner.state != "running":
            raise Conflict("this session is not running a sequence", field="sequence")
        with self._acting(run_id, token):
            run.runner.skip(by=by)

    def set_ramps(self, run_id: str, token: str | None, ramps: RampRatesConfig, *, by: str = "operator") -> None:
        with self._acting(run_id, token) as session:
            session.set_ramps(ramps, by=by)

    def state(self, run_id: str) -> LS.LiveStatePublic:
        """The session as the console renders it."""
        run = self._require(run_id)
        held = self.lease_held(run_id)
        with run.lock:
            return _state_public(run.session, held, self.rig, run.runner)

    def demand(self, run_id: str) -> dict[str, Any] | None:
        run = self.get(run_id)
        if run is None:
            return None
        return dict(vars(run.session.demand))

    def lease_holder(self, run_id: str) -> str | None:
        """Who holds the session's control lease now, if anyone."""
        run = self.get(run_id)
        return run.lease_holder if run is not None and self.lease_held(run_id) else None

    def lease_held(self, run_id: str) -> bool:
        run = self.get(run_id)
        return run is not None and run.lease_token is not None and run.lease_expires > time.monotonic()

    def stop_all(self) -> None:
        with self._lock:
            runs = list(self._runs.values())
        for run in runs:
            with run.lock:
                run.session.stop("shutdown")
            run.stop_requested.set()
        for run in runs:
            if run.thread is not None:
                run.thread.join(timeout=10)

    # --- the paced loop -----------------------------------------------------------------
    def _loop(self, run: LiveRun) -> None:
        session = run.session
        factor = session.config.realtime_factor
        tick = self.settings.live_tick_s
        t0 = time.monotonic()
        run.started_monotonic = run.attended_monotonic = t0
        unattended_s = self.settings.live_unattended_stop_s
        steps_done = 0
        n_events = 0
        max_steps = int(MAX_CATCH_UP_S * 1000)
        last_checkpoint = t0
        try:
            while True:
                target = int((time.monotonic() - t0) * factor * 1000.0)
                n = min(max(0, target - steps_done), max_steps)
                with run.lock:
                    # a completed or failed sequence hands the bench back to the operator
                    driver = run.runner if run.runner is not None and run.runner.state in ("running", "aborted") else session
                    rows = driver.advance(n) if n > 0 else None
                    if run.runner is not None and run.runner.state == "completed" and session.state != "ended":
                        session.complete(run.runner.reason)
                    now = time.monotonic()
                    if (run.lease_token is not None and run.lease_expires > now) or steps_done == 0:
                        # the first tick may include the simulator's compilation: nobody could renew then
                        run.attended_monotonic = now
                    if session.state != "ended" and unattended_s > 0 and now - run.attended_monotonic > unattended_s:
                        session.stop("unattended", unattended_s=unattended_s)
                    new_events = session.events[n_events:]
                    n_events = len(session.events)
                    ended = session.state == "ended"
                    status = session.state if not ended else session.status
                    duration = session.config.max_duration_s
                # after a stall longer than MAX_CATCH_UP_S the session skips ahead rather than racing
                steps_done = steps_done + n if target - steps_done <= max_steps else target
                if rows is not None and len(rows):
                    block = rate_decimate(rows_to_channels(rows), self.settings.stream_sample_rate_hz)
                    self.hub.publish_samples(run.run_id, block)
                    self.hub.publish_status(run.run_id, status, min(1.0, session.time_s / duration))
                for event in new_events:
                    self.hub.publish_event(run.run_id, jsonable(dict(event)))
                if ended:
                    break
                run.stop_requested.clear()
                if time.monotonic() - last_checkpoint >= self.settings.live_checkpoint_s:
                    last_checkpoint = time.monotonic()
                    self._start_checkpoint(run)
                next_tick = t0 + (int((time.monotonic() - t0) / tick) + 1) * tick
                run.stop_requested.wait(max(0.0, next_tick - time.monotonic()))
        except Exception as exc:  # a failed session still ends and is stored
            log.exception("live session %s failed", run.run_id)
            with run.lock:
                session.fail(f"{type(exc).__name__}: {exc}")
        self._finish(run, time.monotonic() - t0)

    def _start_checkpoint(self, run: LiveRun) -> None:
        """Save the session's signals so far in the background (skipped while one is running)."""
        if run.checkpoint is not None and run.checkpoint.is_alive():
            return
        with run.lock:
            rows = run.session.rows()
            events = [jsonable(dict(e)) for e in run.session.events]
        run.checkpoint = threading.Thread(
            target=self._checkpoint, args=(run.run_id, rows, events), daemon=True, name=f"checkpoint-{run.run_id[:8]}"
        )
        run.checkpoint.start()

    def _checkpoint(self, run_id: str, rows: Any, events: list[dict[str, Any]]) -> None:
        if not len(rows):
            return
        try:
            # its own file name, so no reader's cache of the final file can go stale
            signals_file = write_signals(self.settings.signals_dir, f"{run_id}-checkpoint", rows_to_channels(rows))
        except OSError:
            log.exception("checkpoint of live session %s failed", run_id)
            return
        sha256 = file_sha256(self.settings.signals_dir / signals_file)
        size = (self.settings.signals_dir / signals_file).stat().st_size

        self.db.update_run(
            run_id,
            only_if_status=("running",),
            signals_file=signals_file,
            n_samples=len(rows),
            events=events,
            signals_sha256=sha256,
            signals_bytes=size,
            sim_duration_s=float(len(rows)) / 1000.0,
        )

    def _finish(self, run: LiveRun, wall_s: float) -> None:
        if run.checkpoint is not None:
            run.checkpoint.join()  # the final write must not race an older checkpoint
        session = run.session
        with run.lock:
            rows = session.rows()
            status, reason = session.status, session.reason
            events = [jsonable(dict(e)) for e in session.events]
            record: dict[str, Any] = {
                "alarms": session.alarms,
                "transitions": session.transitions,
                "action_log": jsonable(list(session.log)),
                "end_state": session.state,
            }
            if run.runner is not None:
                record |= {
                    "sequence_state": run.runner.state,
                    "stationary_points": run.runner.points,
                    "skipped_steps": run.runner.skipped,
                }
        signals_file = None
        if len(rows):
            try:
                signals_file = write_signals(self.settings.signals_dir, run.run_id, rows_to_channels(rows))
            except OSError as exc:
                status, reason = "failed", f"could not store signals: {exc}"
        n = len(rows)
        sha256 = file_sha256(self.settings.signals_dir / signals_file) if signals_file else None
        size = (self.settings.signals_dir / signals_file).stat().st_size if signals_file else 0

        # the first trip's time, as a batch run's summary gives its overspeed trip (it was null for tripped sessions)
        trip_time_s = next((t.time_s for t in session.transitions if t.to_state == "tripped"), None)
        summary = LiveSummary(**_live_summary(rows, trip_time_s), **record).model_dump()
        self.db.update_run(
            run.run_id,
            status=status,
            reason=reason,
            finished_at=utcnow(),
            wall_duration_s=wall_s,
            events=events,
            signals_file=signals_file,
            n_samples=n,
            signals_sha256=sha256,
            signals_bytes=size,
            sim_duration_s=float(n) / 1000.0,
            progress=1.0,  # ended: whatever the reason, nothing is left to run
            summary={k: v for k, v in summary.items() if v is not None},  # a bench figure of an empty record is absent
        )
        if signals_file is not None:
            (self.settings.signals_dir / f"{run.run_id}-checkpoint.npz").unlink(missing_ok=True)
        with self._lock:
            self._runs.pop(run.run_id, None)
        self.hub.publish_end(run.run_id, status)


_READOUTS = ("speed_rpm", "engine_torque_nm", "dyno_torque_nm", "throttle_deg", "dyno_current_a", "manifold_pressure_kpa")


def _state_public(session: LiveSession, lease_held: bool, rig: RigLimits, runner: SequenceRunner | None) -> LS.LiveStatePublic:
    rig_of = {"overspeed": rig.trip_speed_rpm, "dyno_current": rig.dyno_current_a}
    ranges = session.allowed_ranges()
    ranges["setpoint_rpm"] = (ranges["setpoint_rpm"][0], min(ranges["setpoint_rpm"][1], rig.trip_speed_rpm))
    last = session.rows()[-1:] if session.rows().size else None
    readouts = {} if last is None else {name: float(last[0, CHANNEL_INDEX[name]]) for name in _READOUTS}
    return LS.LiveStatePublic(
        state=session.state,
        safe_cause=session.safe_cause,
        safe_detail=session.safe_detail,
        tail_done=session.tail_done,
        tail_remaining_s=session.tail_remaining_s,
        time_s=session.time_s,
        readouts=readouts,
        lease_held=lease_held,
        demand=dict(vars(session.demand)),
        mode_pair=session.demand.mode_pair,
        engine_control=session.engine_control.describe() if session.engine_control is not None else None,
        ranges={k: LS.RangePublic(min=lo, max=hi) for k, (lo, hi) in ranges.items()},
        ramps=session.ramps,
        unload_interlock=LS.UnloadInterlockPublic(torque_nm=session.interlock.torque_nm, speed_rpm=session.interlock.speed_rpm),
        limits=[
            LS.LimitPublic(
                name=lim.name,
                channel=lim.channel,
                unit=lim.unit,
                warning=lim.warning,
                trip=lim.trip,
                delay_s=lim.delay_s,
                reaction=lim.reaction,
                rig_limit=rig_of.get(lim.name),
            )
            for lim in session.monitor.limits.values()
        ],
        alarms=[LS.AlarmPublic(**asdict(a)) for a in session.alarms],
        transitions=[LS.TransitionPublic(**asdict(t)) for t in session.transitions],
        sequence=None if runner is None else _sequence_public(runner),
    )


def _sequence_public(runner: SequenceRunner) -> LS.SequenceProgressPublic:
    index = min(max(runner.index, -1), len(runner.steps) - 1)
    return LS.SequenceProgressPublic(
        state=runner.state,
        step=index + 1,
        n_steps=len(runner.steps),
        label=runner.steps[index].label if index >= 0 else "",
        phase=runner.phase,
        n_points=len(runner.points),
        skipped=[LS.SkippedStepPublic(**asdict(k)) for k in runner.skipped],
    )


def _live_summary(rows: Any, trip_time_s: float | None) -> dict[str, Any]:
    if len(rows):
        summary = summarize_channels(rows_to_channels(rows), trip_time_s=trip_time_s)
    else:
        summary = BenchSummary(n_samples=0, duration_s=0.0, trip_time_s=trip_time_s)
    return summary.model_dump(exclude_none=True)
