"""The closed-loop identification experiment (paper §3-4, Fig. 7).

The dyno holds the speed reference, the throttle rests at the operating point until the
bench is detected steady, then an excitation is added to the throttle and the speed error
is recorded.  Engine torque is rebuilt from that error (Eq. 17) and each requested model
is fitted on the estimation record and scored on held-out records (a down-sweep chirp
and throttle steps), all in deviations from the operating point, which the models keep.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from engine_core import signals
from engine_core.config import IdentificationConfig
from engine_core.errors import DataError
from engine_core.identification._data import decimate, decimation_factor
from engine_core.identification.estimate import identify
from engine_core.identification.metrics import fit_percent, rmse
from engine_core.identification.reconstruction import LowPass, reconstruct_engine_torque
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench, build_tables, engine_steady_state
from engine_core.plant.params import LimitParams, SensorParams

#: Torque swing the automatic excitation amplitude aims at [Nm].
TARGET_TORQUE_SWING_NM = 12.0
SETTLE_WINDOW_S = 0.5
#: Steady-state history kept in front of each excitation, s. The records start at rest at
#: the operating point (deviations 0), and the chirps start with a step (cos 0 = 1): with this
#: history the anti-alias decimation sees that step and the models start from the right
#: (zero) initial condition. Held-out fits are scored on the excitation samples only.
PRE_HISTORY_S = 0.2

#: Estimator options of the bench. The engine has a 30 ms induction-to-power dead time (plus
#: the 20 ms ETC lag), so every model gets an explicit input delay picked from the estimation
#: record (``nk="auto"``: best 2nd-order output-error fit over 0..0.1 s; 4 samples = 40 ms at
#: 100 Hz). The estimators' own default stays the paper's nk = 0 (Eq. 19/20, direct term u(t)).
BENCH_OPTIONS: dict[str, dict[str, Any]] = {
    "ss": {"nk": "auto"},
    "narx": {"nk": "auto"},
    "hw": {"nk": "auto"},
    "tf": {"nk": "auto"},
}


@dataclass(frozen=True)
class Record:
    """One recorded experiment: full bench channels and the rebuilt torque."""

    name: str
    channels: dict[str, np.ndarray]
    excitation_start: int
    settle_time_s: float
    torque_reconstructed_nm: np.ndarray
    torque_true_filtered_nm: np.ndarray


def default_amplitude_deg(config: IdentificationConfig) -> float:
    """Excitation amplitude giving about ±12 Nm of torque at the operating point, 0.3-3 deg."""
    params = config.plant.to_params()
    tables = build_tables(params, LimitParams(), SensorParams())
    a = config.throttle_deg
    t_hi = engine_steady_state(params, tables, a + 0.25, config.speed_rpm).engine_torque_nm
    t_lo = engine_steady_state(params, tables, a - 0.25, config.speed_rpm).engine_torque_nm
    gain = max((t_hi - t_lo) / 0.5, 1e-3)
    return float(np.clip(TARGET_TORQUE_SWING_NM / gain, 0.3, 3.0))


def excitation_signal(config: IdentificationConfig, kind: str, t: np.ndarray, amplitude: float) -> np.ndarray:
    """Throttle excitation [deg] around the operating point of record ``kind`` ("estimation", "chirp" or "steps")."""
    ex = config.excitation
    if kind == "estimation":
        if ex.type == "chirp":
            return signals.chirp(t, amplitude, ex.start_hz, ex.end_hz, ex.duration_s)
        if ex.type == "multisine":
            return signals.multisine(t, amplitude, ex.start_hz, ex.end_hz, ex.n_tones, ex.seed)
        return signals.prbs(t, amplitude, ex.bit_time_s, ex.seed)
    if kind == "chirp":  # held out: the same band swept downwards
        return signals.chirp(t, amplitude, ex.end_hz, ex.start_hz, ex.duration_s)
    step = ex.duration_s / 6.0
    levels = [
        (step, amplitude),
        (2 * step, -amplitude),
        (3 * step, 0.5 * amplitude),
        (4 * step, -0.5 * amplitude),
        (5 * step, 0.0),
    ]
    return signals.steps(t, 0.0, levels)


def run_record(config: IdentificationConfig, kind: str, amplitude: float, lowpass: LowPass, seed: int) -> Record:
    """Settle at the operating point (detected), then excite and record."""
    bench = Bench(
        config.plant.to_params(),
        sensors=SensorParams(**config.noise.model_dump()),
        throttle_deg=config.throttle_deg,
        speed_rpm=config.speed_rpm,
        seed=seed,
    )
    window = int(SETTLE_WINDOW_S / bench.dt_s)
    max_windows = int(np.ceil(config.max_settle_s / SETTLE_WINDOW_S))
    tol_rpm = 0.5 + 6.0 * config.noise.speed_noise_rpm
    blocks: list[np.ndarray] = []
    ones = np.ones(window)
    previous_v = np.nan
    for _ in range(max_windows):
        block, _code = bench.advance(config.throttle_deg * ones, ones.astype(np.int64), config.speed_rpm * ones, 0 * ones)
        blocks.append(block.copy())
        mean_v = float(np.mean(block[L.O_V_CTRL]))
        # Steady: speed within the noise band and the dyno's control effort no longer drifting.
        if np.ptp(block[L.O_SPEED_MEAS]) < tol_rpm and abs(mean_v - previous_v) < 0.01:
            break
        previous_v = mean_v
    else:
        raise DataError(f"the bench did not settle within max_settle_s = {config.max_settle_s:g} s")
    settle_time = bench.time_s
    n = round(config.excitation.duration_s / bench.dt_s)
    t = np.arange(n) * bench.dt_s
    throttle = config.throttle_deg + excitation_signal(config, kind, t, amplitude)
    block, code = bench.advance(throttle, np.ones(n, dtype=np.int64), np.full(n, config.speed_rpm), np.zeros(n))
    if code != L.CODE_OK:
        raise DataError(f"the {kind} record ended early (kernel code {code}): reduce the excitation amplitude")
    blocks.append(block)
    full = np.concatenate(blocks, axis=1)
    channels = {name: full[k] for k, (name, _) in enumerate(L.CHANNELS)}
    rec = reconstruct_engine_torque(
        channels["speed_error_rpm"], config.speed_rpm, float(channels["dyno_control_voltage_v"][0]), bench.params, lowpass
    )
    return Record(
        kind, channels, full.shape[1] - n, settle_time, rec.torque_filtered_nm, lowpass.apply(channels["engine_torque_nm"])
    )


def frequency_response(model: Any, n_points: int = 200) -> dict[str, list[float]] | None:
    """Bode data of a linear model (``to_control()``), up to its Nyquist frequency; None otherwise."""
    to_control = getattr(model, "to_control", None)
    if to_control is None:
        return None
    sys = to_control()
    dt = sys.dt if sys.dt not in (0, None, True) else None
    top = np.pi / dt * 0.99 if dt else 2.0 * np.pi * 50.0
    w = np.geomspace(2.0 * np.pi * 0.01, top, n_points)
    h = np.asarray(sys(np.exp(1j * w * dt) if dt else 1j * w)).ravel()
    delay = float(getattr(model, "delay_s", 0.0)) if not dt else 0.0
    h = h * np.exp(-1j * w * delay)
    return {
        "frequency_hz": (w / (2.0 * np.pi)).tolist(),
        "magnitude_db": (20.0 * np.log10(np.maximum(np.abs(h), 1e-300))).tolist(),
        "phase_deg": np.degrees(np.unwrap(np.angle(h))).tolist(),
    }


def _model_io(rec: Record, config: IdentificationConfig, u0: float, y0: float) -> tuple[np.ndarray, np.ndarray]:
    """Input/output deviations from ``PRE_HISTORY_S`` before the excitation to the end."""
    sl = slice(max(0, rec.excitation_start - round(PRE_HISTORY_S * 1000)), None)
    y = rec.torque_reconstructed_nm if config.output == "reconstructed" else rec.channels["torque_flange_nm"]
    return rec.channels["throttle_command_deg"][sl] - u0, y[sl] - y0


def run_identification(
    config: IdentificationConfig,
    *,
    on_progress: Callable[[float, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Run the experiment and fit every requested model.

    Returns
    -------
    dict
        ``channels`` (estimation record, 1 kHz, plus the rebuilt torque), ``summary``
        (fit %, reconstruction error, settle time, amplitude, timings), ``models``
        (``to_dict()`` of each fitted model with its name), and ``cancelled``.
    """

    def progress(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(f, msg)

    t_start = time.perf_counter()
    amplitude = config.excitation.amplitude_deg or default_amplitude_deg(config)
    lowpass = LowPass(config.filter_order, config.filter_cutoff_hz, 1e-3)
    kinds = ["estimation", *config.validation]
    records: dict[str, Record] = {}
    for j, kind in enumerate(kinds):
        progress(0.4 * j / len(kinds), f"recording the {kind} experiment")
        records[kind] = run_record(config, kind, amplitude, lowpass, config.seed + j)
        if should_cancel is not None and should_cancel():
            return {"cancelled": True, "channels": records["estimation"].channels, "summary": {}, "models": []}
    est = records["estimation"]
    pre = slice(max(0, est.excitation_start - int(SETTLE_WINDOW_S * 1000)), est.excitation_start)
    u0 = config.throttle_deg
    y_src = est.torque_reconstructed_nm if config.output == "reconstructed" else est.channels["torque_flange_nm"]
    y0 = float(np.mean(y_src[pre]))
    u, y = _model_io(est, config, u0, y0)
    sl = slice(est.excitation_start, None)
    recon = {
        "filtered_rms_nm": rmse(est.torque_true_filtered_nm[sl], est.torque_reconstructed_nm[sl]),
        "filtered_fit_percent": fit_percent(est.torque_true_filtered_nm[sl], est.torque_reconstructed_nm[sl]),
        "raw_rms_nm": rmse(est.channels["engine_torque_nm"][sl], est.torque_reconstructed_nm[sl]),
        "raw_fit_percent": fit_percent(est.channels["engine_torque_nm"][sl], est.torque_reconstructed_nm[sl]),
    }
    factor = decimation_factor(1e-3, config.decimate_to_hz)
    summary: dict[str, Any] = {
        "operating_point": {"speed_rpm": config.speed_rpm, "throttle_deg": u0, "torque_nm": y0},
        "amplitude_deg": amplitude,
        "settle_time_s": est.settle_time_s,
        "reconstruction": recon,
        "filter": {"order": config.filter_order, "cutoff_hz": config.filter_cutoff_hz},
        "decimate_to_hz": config.decimate_to_hz,
        "methods": {},
    }
    models: list[dict[str, Any]] = []
    held_out = {k: _model_io(records[k], config, u0, y0) for k in config.validation}
    first_val = held_out[config.validation[0]] if config.validation else (None, None)
    record_delay: int | None = None  # the dead time belongs to the plant: estimate it once per record
    traces: dict[str, dict[str, Any]] = {}
    simulated: dict[str, np.ndarray] = {}
    for j, method in enumerate(config.methods):
        if should_cancel is not None and should_cancel():
            return {"cancelled": True, "channels": est.channels, "summary": summary, "models": models}
        progress(0.4 + 0.6 * j / len(config.methods), f"fitting {method}")
        options: dict[str, Any] = dict(BENCH_OPTIONS.get(method, {}))
        if method == "ss":
            options["order"] = config.ss_order
        if options.get("nk") == "auto" and record_delay is not None:
            options["nk"] = record_delay
        model = identify(
            method, u=u, y=y, dt_s=1e-3, u_val=first_val[0], y_val=first_val[1], decimate_to_hz=config.decimate_to_hz, **options
        ).with_offsets(u0, y0)
        if record_delay is None and model.report.input_delay is not None:
            record_delay = int(model.report.input_delay)
        entry: dict[str, Any] = {
            "fit_percent_estimation": model.report.fit_percent,
            "elapsed_s": model.report.elapsed_s,
            "converged": model.report.converged,
            "warnings": list(model.report.warnings),
            "input_delay_samples": model.report.input_delay,
            "input_delay_s": None if model.report.input_delay is None else model.report.input_delay * model.dt_s,
        }
        for name, (uv, yv) in held_out.items():
            ud, yd = decimate(uv, factor), decimate(yv, factor)
            # From rest (the record starts in steady state); scored from the excitation on.
            first = (records[name].excitation_start - (records[name].channels["time_s"].size - uv.size)) // factor
            y_sim = model.simulate(ud)
            entry[f"fit_percent_{name}"] = fit_percent(yd[first:], y_sim[first:])
            trace = traces.setdefault(
                name,
                {"time_s": np.round(np.arange(len(yd)) * model.dt_s, 4).tolist(), "measured_nm": np.round(yd + y0, 4).tolist()},
            )
            trace[method] = np.round(y_sim + y0, 4).tolist()
        entry["residuals"] = {
            "autocorrelation": list(model.report.residual_autocorrelation),
            "input_cross_correlation": list(model.report.input_residual_crosscorrelation),
            "band": model.report.correlation_band,
        }
        entry["bode"] = frequency_response(model)
        y_est = model.simulate(decimate(u, factor)) + y0
        simulated[method] = np.repeat(y_est, factor)
        zeros, poles = getattr(model, "zeros", None), getattr(model, "poles", None)
        if zeros is not None and poles is not None:
            entry["zeros"] = [[float(np.real(z)), float(np.imag(z))] for z in zeros]
            entry["poles"] = [[float(np.real(p)), float(np.imag(p))] for p in poles]
            entry["minimum_phase"] = bool(getattr(model, "is_minimum_phase", False))
        summary["methods"][method] = entry
        models.append(
            {
                "name": f"{method} @ {u0:g} deg / {config.speed_rpm:g} rpm",
                "method": method,
                "model": model.to_dict(),
                "operating_point": {"throttle_deg": u0, "speed_rpm": config.speed_rpm},
            }
        )
    summary["held_out_traces"] = traces
    summary["elapsed_s"] = time.perf_counter() - t_start
    channels = dict(est.channels)
    channels["torque_reconstructed_nm"] = est.torque_reconstructed_nm
    channels["torque_true_filtered_nm"] = est.torque_true_filtered_nm
    n_all, start = len(est.channels["time_s"]), max(0, est.excitation_start - round(PRE_HISTORY_S * 1000))
    for key, y_sim in simulated.items():
        full = np.full(n_all, np.nan)
        m = min(len(y_sim), n_all - start)
        full[start : start + m] = y_sim[:m]
        channels[f"{key}_simulated_nm"] = full
    progress(1.0, "done")
    return {"cancelled": False, "channels": channels, "summary": summary, "models": models}
