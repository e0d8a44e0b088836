"""Run a bench config end to end: inputs from the config, chunked stepping, result.

A run advances the :class:`~engine_core.plant.bench.Bench` in chunks so that a caller
can report progress, stream rows and cancel between chunks; a chunk boundary changes
nothing in the numbers (the noise streams and the kernel are chunk-invariant).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from engine_core import signals
from engine_core.config import BenchConfig, LoadProfile, ThrottleSignal
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench
from engine_core.plant.params import LimitParams, SensorParams
from engine_core.summaries import BenchSummary, summarize_channels

Status = Literal["succeeded", "tripped", "failed", "cancelled"]

_FLAG_EVENTS = (
    (L.FLAG_OVERSPEED_WARNING, "overspeed_warning", "measured speed above the overspeed warning threshold"),
    (L.FLAG_VOLTAGE_CLAMP, "voltage_clamp", "dyno voltage at the bus limit"),
    (L.FLAG_CURRENT_CLAMP, "current_clamp", "dyno current at its limit"),
    (L.FLAG_FUEL_CUT, "fuel_cut", "fuel cut (rev limiter or trip)"),
    (L.FLAG_TRIP, "trip", "overspeed trip: throttle closed, fuel cut, dyno braking"),
)


@dataclass(frozen=True)
class SimulationResult:
    """Named channels on a common time base, plus status, events and a summary."""

    time_s: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    status: Status
    reason: str = ""
    trip_time_s: float | None = None
    events: tuple[dict[str, object], ...] = ()
    summary: BenchSummary = field(default_factory=lambda: BenchSummary(n_samples=0, duration_s=0.0))


class ThrottleController(Protocol):
    """An external throttle controller, called once per control period."""

    def __call__(self, time_s: float, previous: np.ndarray, /) -> float:
        """The throttle [deg] from the previous sample's channel vector (NaN before the first sample)."""
        ...


def throttle_signal(spec: ThrottleSignal, time_s: np.ndarray) -> np.ndarray:
    """Throttle command [deg] of a throttle signal spec on ``time_s``."""
    t = time_s
    match spec.type:
        case "constant":
            return signals.constant(t, spec.value_deg)
        case "steps":
            return signals.steps(t, spec.initial_deg, spec.steps)
        case "ramp":
            return signals.ramp(t, spec.start_deg, spec.end_deg, spec.start_s, spec.end_s)
        case "chirp":
            return spec.offset_deg + signals.chirp(
                t, spec.amplitude_deg, spec.start_hz, spec.end_hz, spec.duration_s, spec.start_s
            )
        case "multisine":
            return spec.offset_deg + signals.multisine(
                t, spec.amplitude_deg, spec.min_hz, spec.max_hz, spec.n_tones, spec.seed, spec.start_s
            )
        case "prbs":
            return spec.offset_deg + signals.prbs(t, spec.amplitude_deg, spec.bit_time_s, spec.seed, spec.start_s)
        case "table":
            return signals.table(t, spec.points)
    raise AssertionError(spec)


def load_signal(spec: LoadProfile, time_s: np.ndarray) -> np.ndarray:
    """Dyno torque command [Nm] (absorbed, positive brakes) of a load profile on ``time_s``."""
    t = time_s
    match spec.type:
        case "constant":
            return signals.constant(t, spec.torque_nm)
        case "ramp":
            return signals.ramp(t, spec.start_nm, spec.end_nm, spec.start_s, spec.end_s)
        case "steps":
            return signals.steps(t, spec.initial_nm, spec.steps)
        case "sine":
            return signals.sine(t, spec.offset_nm, spec.amplitude_nm, spec.frequency_hz, spec.start_s)
        case "table":
            return signals.table(t, spec.points)
    raise AssertionError(spec)


@dataclass(frozen=True)
class BenchInputs:
    """Per-period input arrays of a run."""

    time_s: np.ndarray
    throttle_cmd_deg: np.ndarray
    mode: np.ndarray
    setpoint_rpm: np.ndarray
    load_torque_nm: np.ndarray


def bench_inputs(config: BenchConfig, dt_s: float) -> BenchInputs:
    """Sample every open-loop input of a bench config at the control rate."""
    n = round(config.duration_s / dt_s)
    t = np.arange(n) * dt_s
    mode = np.full(n, L.MODE_NAMES[config.dyno.mode], dtype=np.int64)
    setpoint = np.full(n, config.dyno.setpoint_rpm)
    for ev in sorted(config.dyno.events, key=lambda e: e.time_s):
        later = t >= ev.time_s
        if ev.mode is not None:
            mode[later] = L.MODE_NAMES[ev.mode]
        if ev.setpoint_rpm is not None:
            setpoint[later] = ev.setpoint_rpm
    return BenchInputs(t, throttle_signal(config.throttle, t), mode, setpoint, load_signal(config.dyno.load, t))


def make_bench(config: BenchConfig) -> Bench:
    """The bench of a config, in steady state at its initial operating point."""
    return Bench(
        config.plant.to_params(),
        limits=LimitParams(**config.limits.model_dump()),
        sensors=SensorParams(**config.noise.model_dump()),
        throttle_deg=(
            config.initial.throttle_deg
            if config.initial.throttle_deg is not None
            else float(throttle_signal(config.throttle, np.zeros(1))[0])
        ),
        speed_rpm=config.initial.speed_rpm,
        mode=config.dyno.mode,
        load_torque_nm=float(load_signal(config.dyno.load, np.zeros(1))[0]),
        setpoint_ramp_rpm_per_s=config.dyno.ramp_rate_rpm_per_s,
        seed=config.seed,
    )


class FlagEvents:
    """Limit-flag onsets as events ``{time_s, kind, message}``, fed block by block.

    A flag that comes back within ``min_off_s`` of last being on continues the same
    episode and logs nothing new, so a current clamp chattering every few periods is one
    event, not dozens.  The events do not depend on how the samples are split into blocks.

    Parameters
    ----------
    min_off_s
        Shortest off time [s] that ends an episode; must exceed the sample period.
    """

    def __init__(self, min_off_s: float = 0.5) -> None:
        if not min_off_s > 0.0:
            raise ValueError(f"min_off_s must be positive, got {min_off_s!r}")
        self.min_off_s = min_off_s
        self._last_on_s: dict[int, float] = {}

    def feed(self, time_s: np.ndarray, flags: np.ndarray) -> list[dict[str, object]]:
        """The episodes that start in this block, in time order."""
        t = np.asarray(time_s, dtype=float)
        f = np.asarray(flags).astype(np.int64)
        events: list[dict[str, object]] = []
        for bit, kind, message in _FLAG_EVENTS:
            on = np.flatnonzero(f & bit)
            if not len(on):
                continue
            previous_on_s = np.concatenate(([self._last_on_s.get(bit, -np.inf)], t[on[:-1]]))
            starts = on[t[on] - previous_on_s > self.min_off_s]
            events.extend({"time_s": float(t[k]), "kind": kind, "message": message} for k in starts)
            self._last_on_s[bit] = float(t[on[-1]])
        events.sort(key=lambda e: float(e["time_s"]))  # type: ignore[arg-type]
        return events


def result_from_block(block: np.ndarray, status: Status, reason: str, trip_time_s: float | None = None) -> SimulationResult:
    """Wrap a channel-major kernel output block as a :class:`SimulationResult`."""
    channels = {name: block[k] for k, (name, _) in enumerate(L.CHANNELS)}
    t = channels["time_s"]
    return SimulationResult(
        time_s=t,
        channels=channels,
        units=dict(L.CHANNEL_UNITS),
        status=status,
        reason=reason,
        trip_time_s=trip_time_s,
        events=tuple(FlagEvents().feed(t, channels["flags"])),
        summary=summarize_channels(channels, trip_time_s=trip_time_s),
    )


def status_of(code: int, last: np.ndarray) -> tuple[Status, str, float | None]:
    """Run status, reason and trip time of a kernel `CODE_*` with the last written sample."""
    if code == L.CODE_TRIPPED:
        t_trip = float(last[L.O_TIME])
        return "tripped", f"overspeed trip at {t_trip:.3f} s: measured {float(last[L.O_SPEED_MEAS]):.0f} rpm", t_trip
    if code == L.CODE_NONFINITE:
        return "failed", "non-finite simulator state (NaN or inf) detected", None
    return "succeeded", "", None


def simulate_bench(
    config: BenchConfig,
    *,
    chunk_s: float = 1.0,
    on_chunk: Callable[[np.ndarray, float], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    controller: ThrottleController | None = None,
) -> SimulationResult:
    """Simulate a bench config.

    Parameters
    ----------
    config
        A validated bench config.
    chunk_s
        Simulated time per chunk [s] between callbacks.
    on_chunk
        Called after each chunk with its channel-major ``(N_CHANNELS, m)`` block and the
        fraction done (0-1].
    should_cancel
        Polled between chunks; a true answer ends the run with status ``cancelled``.
    controller
        External throttle controller, called once per period with the previous sample
        (channel vector); it replaces the config's throttle signal.
    """
    bench = make_bench(config)
    inputs = bench_inputs(config, bench.dt_s)
    n = len(inputs.time_s)
    out = np.empty((L.N_CHANNELS, n))
    chunk = max(1, round(chunk_s / bench.dt_s))
    status: Status = "succeeded"
    reason, trip_time = "", None
    k = 0
    throttle = inputs.throttle_cmd_deg
    if controller is not None:
        throttle = throttle.copy()
    while k < n:
        end = min(n, k + chunk)
        if controller is None:
            block, code = bench.advance(
                throttle[k:end], inputs.mode[k:end], inputs.setpoint_rpm[k:end], inputs.load_torque_nm[k:end], out, k
            )
            done = block.shape[1]
        else:
            done, code = 0, L.CODE_OK
            speed_noise, flange_noise = bench.draw_noise(end - k)
            while k + done < end and code == L.CODE_OK:
                j = k + done
                previous = out[:, j - 1] if j > 0 else np.full(L.N_CHANNELS, np.nan)
                throttle[j] = controller(float(inputs.time_s[j]), previous)
                step, code = bench.step_arrays(
                    throttle[j : j + 1],
                    inputs.mode[j : j + 1],
                    inputs.setpoint_rpm[j : j + 1],
                    inputs.load_torque_nm[j : j + 1],
                    speed_noise[done : done + 1],
                    flange_noise[done : done + 1],
                    out,
                    j,
                )
                done += step
        k += done
        if on_chunk is not None and done:
            on_chunk(out[:, k - done : k], k / n)
        if code != L.CODE_OK:
            status, reason, trip_time = status_of(code, out[:, k - 1] if k else np.zeros(L.N_CHANNELS))
            break
        if should_cancel is not None and should_cancel() and k < n:
            status, reason = "cancelled", f"cancelled at {k * bench.dt_s:.3f} s"
            break
    return result_from_block(out[:, :k], status, reason, trip_time)
