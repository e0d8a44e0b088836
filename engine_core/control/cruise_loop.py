"""The cruise loop compiled: the cruise controller and the bench kernel in one numba call per run.

:class:`~engine_core.control.cruise_controller.CruiseController` is the reference.

Called once per 1 ms period from Python, the controller costs about 30 us a sample, so a
30 s run spent 1 s in the interpreter and the paper run's 43 cruise runs most of its time.
:func:`run_cruise_loop` does the same arithmetic in the same order (speed filter, schedule
segment and weights, the observers' direct-form II transposed filters and delay lines, the
velocity PID with one rate and range limiter for PID + DOB) and steps the bench's
:func:`~engine_core.plant.kernel.run_kernel` one period at a time between controller
updates.  It releases the GIL, so runs can go side by side on threads.  A test checks it
against the Python controller stepped by :func:`~engine_core.simulation.simulate_bench`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine_core.config import BenchConfig
from engine_core.control.cruise_controller import CruiseController
from engine_core.plant import layout as L
from engine_core.plant.kernel import run_kernel
from engine_core.simulation import SimulationResult, bench_inputs, make_bench, result_from_block, status_of

#: Rows of the per-observer filter arrays: the throttle path (Q) and the measurement path.
_THROTTLE, _MEASUREMENT = 0, 1
#: Columns of the controller's scalar vector.
_SPEED_RPM, _THROTTLE0, _LOAD0, _ALPHA, _DT, _MIN, _MAX, _RATE = range(8)


@njit(cache=True, nogil=True, error_model="numpy")
def _segment(x: np.ndarray, t: float, extrapolate: bool) -> tuple[int, float]:
    """:meth:`GainSchedule.segment <engine_core.control.gain_schedule.GainSchedule.segment>`."""
    n = x.shape[0]
    if n == 1:
        return 0, 0.0
    if not extrapolate:
        t = min(max(t, x[0]), x[n - 1])
    i = 0
    while i < n and x[i] < t:  # bisect_left
        i += 1
    j = min(max(i - 1, 0), n - 2)
    return j, (t - x[j]) / (x[j + 1] - x[j])


@njit(cache=True, nogil=True, error_model="numpy")
def _weights(x: np.ndarray, t: float, extrapolate: bool, w: np.ndarray) -> None:
    """:meth:`GainSchedule.weights` into ``w`` (one entry per scheduling point)."""
    w[:] = 0.0
    if x.shape[0] == 1:
        w[0] = 1.0
        return
    j, f = _segment(x, t, extrapolate)
    w[j] = 1.0 - f
    w[j + 1] = f


@njit(cache=True, nogil=True, error_model="numpy")
def _filter_step(b: np.ndarray, a: np.ndarray, z: np.ndarray, n: int, x: float) -> float:
    """:meth:`DiscreteFilter.step <engine_core.control.disturbance_observer.DiscreteFilter.step>` (``n`` states)."""
    if n == 0:
        return b[0] * x
    y = b[0] * x + z[0]
    for k in range(n - 1):
        z[k] = b[k + 1] * x + z[k + 1] - a[k + 1] * y
    z[n - 1] = b[n] * x - a[n] * y
    return y


@njit(cache=True, nogil=True, error_model="numpy")
def run_cruise_loop(
    state: np.ndarray,
    buf: np.ndarray,
    c: np.ndarray,
    psi_tab: np.ndarray,
    cev_tab: np.ndarray,
    boost_tab: np.ndarray,
    fric_tab: np.ndarray,
    area_tab: np.ndarray,
    turbo_decay_tab: np.ndarray,
    mode: np.ndarray,
    setpoint_rpm: np.ndarray,
    load_nm: np.ndarray,
    speed_noise_rpm: np.ndarray,
    flange_noise_nm: np.ndarray,
    throttle_cmd_deg: np.ndarray,
    out: np.ndarray,
    scalars: np.ndarray,
    sched_x: np.ndarray,
    sched_gains: np.ndarray,
    extrapolate: bool,
    measured: bool,
    filt_b: np.ndarray,
    filt_a: np.ndarray,
    filt_z: np.ndarray,
    filt_n: np.ndarray,
    delay_line: np.ndarray,
    delay_n: np.ndarray,
    table_load_nm: np.ndarray,
    table_throttle_deg: np.ndarray,
) -> tuple[int, int]:
    """Run the cruise controller and the bench over ``len(mode)`` periods, in place.

    Parameters
    ----------
    state, buf, c, psi_tab ... turbo_decay_tab, mode, setpoint_rpm, load_nm, speed_noise_rpm, flange_noise_nm, out
        As :func:`~engine_core.plant.kernel.run_kernel` (``throttle_cmd_deg`` is written here).
    scalars : ndarray, shape (8,)
        Set-point speed [rpm], start throttle [deg], start load [Nm], speed-filter
        coefficient, period [s], throttle range [deg] and rate limit [deg/s].
    sched_x, sched_gains : ndarray, shapes (n_points,), (n_points, 4)
        The controller's gain schedule (kp, ki, kd, derivative filter) and its off-grid rule.
    measured : bool
        Measured-load observers (velocity-form feed-forward) instead of unmeasured ones.
    filt_b, filt_a, filt_z : ndarray, shape (n_observers, 2, m)
        Normalised coefficients and states of each observer's throttle and measurement filters.
    filt_n : ndarray of int64, shape (n_observers, 2)
        Their state counts.
    delay_line, delay_n : ndarray, shapes (n_observers, n_max), (n_observers,)
        The throttle paths' delay lines and their lengths in samples.
    table_load_nm, table_throttle_deg : ndarray
        The measured-load observers' scheduling table (empty: schedule by the applied throttle).

    Returns
    -------
    n_done, code
        As :func:`~engine_core.plant.kernel.run_kernel`.
    """
    n = mode.shape[0]
    n_obs = filt_b.shape[0]
    speed, thr0, load0, alpha, dt = scalars[_SPEED_RPM], scalars[_THROTTLE0], scalars[_LOAD0], scalars[_ALPHA], scalars[_DT]
    lo, hi, max_du = scalars[_MIN], scalars[_MAX], scalars[_RATE] * scalars[_DT]
    weights = np.ones(max(n_obs, 1))
    ff_outs = np.zeros(n_obs)
    heads = np.zeros(n_obs, dtype=np.int64)
    speed_filtered = speed
    output, applied = thr0, thr0
    prev_error, prev_meas, prev_d = math.nan, math.nan, 0.0
    ff_deg = 0.0
    done, code = 0, L.CODE_OK
    for j in range(n):
        first = j == 0
        raw = speed if first else out[L.O_SPEED_MEAS, j - 1]
        speed_filtered += alpha * (raw - speed_filtered)
        meas = speed_filtered
        comp = 0.0
        if n_obs > 0:
            if n_obs > 1:
                _weights(sched_x, applied, extrapolate, weights)
            if measured:
                load = load0 if first else out[L.O_LOAD, j - 1]
                if n_obs > 1 and table_load_nm.shape[0] > 0:
                    _weights(sched_x, np.interp(load, table_load_nm, table_throttle_deg), extrapolate, weights)
                acc = 0.0
                for i in range(n_obs):
                    y = _filter_step(
                        filt_b[i, _MEASUREMENT], filt_a[i, _MEASUREMENT], filt_z[i, _MEASUREMENT], filt_n[i, 1], load - load0
                    )
                    acc += weights[i] * (y - ff_outs[i])
                    ff_outs[i] = y
                ff_deg += acc
                comp = ff_deg
            else:
                dev_thr = applied - thr0
                dev_w = (meas - speed) * (math.pi / 30.0)
                for i in range(n_obs):
                    x = dev_thr
                    if delay_n[i] > 0:
                        x = delay_line[i, heads[i]]
                        delay_line[i, heads[i]] = dev_thr
                        heads[i] = (heads[i] + 1) % delay_n[i]
                    y = _filter_step(filt_b[i, _THROTTLE], filt_a[i, _THROTTLE], filt_z[i, _THROTTLE], filt_n[i, 0], x)
                    y = y - _filter_step(
                        filt_b[i, _MEASUREMENT], filt_a[i, _MEASUREMENT], filt_z[i, _MEASUREMENT], filt_n[i, 1], dev_w
                    )
                    comp += weights[i] * y
        # The gains at the applied throttle (GainSchedule.gains_at), then VelocityPID.step.
        k, f = _segment(sched_x, applied, extrapolate)
        kp, ki, kd, tf = sched_gains[k, 0], sched_gains[k, 1], sched_gains[k, 2], sched_gains[k, 3]
        if f != 0.0:
            g = 1.0 - f
            kp = max(g * kp + f * sched_gains[k + 1, 0], 0.0)
            ki = max(g * ki + f * sched_gains[k + 1, 1], 0.0)
            kd = max(g * kd + f * sched_gains[k + 1, 2], 0.0)
            tf = max(g * tf + f * sched_gains[k + 1, 3], 1e-4)
        error = speed - meas
        if math.isnan(prev_error):
            prev_error, prev_meas = error, meas
        a = tf / (tf + dt)
        d = a * prev_d - (1.0 - a) * kd * (meas - prev_meas) / dt
        du = kp * (error - prev_error) + ki * error * dt + (d - prev_d)
        wanted = output + du + comp
        step = min(max(wanted - applied, -max_du), max_du)
        applied = min(max(applied + step, lo), hi)
        output = applied - comp
        prev_error, prev_meas, prev_d = error, meas, d
        throttle_cmd_deg[j] = applied
        n_step, code = run_kernel(
            state,
            buf,
            c,
            psi_tab,
            cev_tab,
            boost_tab,
            fric_tab,
            area_tab,
            turbo_decay_tab,
            throttle_cmd_deg[j : j + 1],
            mode[j : j + 1],
            setpoint_rpm[j : j + 1],
            load_nm[j : j + 1],
            speed_noise_rpm[j : j + 1],
            flange_noise_nm[j : j + 1],
            out,
            j,
        )
        done += n_step
        if code != L.CODE_OK:
            break
    return done, code


def simulate_cruise_loop(config: BenchConfig, controller: CruiseController) -> SimulationResult:
    """:func:`~engine_core.simulation.simulate_bench` of ``config`` under ``controller``, compiled.

    ``controller`` must be fresh (not yet stepped): the loop starts from its initial state.
    """
    bench = make_bench(config)
    inputs = bench_inputs(config, bench.dt_s)
    n = len(inputs.time_s)
    out = np.empty((L.N_CHANNELS, n))
    speed_noise, flange_noise = bench.draw_noise(n)
    obs = controller.observers
    filters = [(o.throttle_discrete, o.measurement_discrete) for o in obs]
    m = max([len(f.b) for pair in filters for f in pair], default=1)
    filt_b = np.zeros((len(obs), 2, m))
    filt_a = np.zeros((len(obs), 2, m))
    filt_n = np.zeros((len(obs), 2), dtype=np.int64)
    for i, pair in enumerate(filters):
        for r, f in enumerate(pair):
            filt_b[i, r, : len(f.b)] = f.b
            filt_a[i, r, : len(f.a)] = f.a
            filt_n[i, r] = len(f.z)
    delay_n = np.array([o.delay_samples for o in obs], dtype=np.int64)
    lim = controller.limits
    scalars = np.array(
        [
            controller.speed_rpm,
            controller.throttle0,
            controller.load0,
            controller.speed_alpha,
            controller.pid.dt_s,
            lim.min_deg,
            lim.max_deg,
            lim.rate_deg_per_s,
        ]
    )
    sched = controller.schedule
    gains = np.array([[g.kp_deg_per_rpm, g.ki_deg_per_rpm_s, g.kd_deg_s_per_rpm, g.derivative_filter_s] for g in sched.gains])
    table = controller.load_table if controller.load_table is not None else (np.zeros(0), np.zeros(0))
    t = bench.tables
    done, code = run_cruise_loop(
        bench.state,
        bench.buffer,
        t.constants,
        t.psi,
        t.c_ev,
        t.boost_pa,
        t.friction_base_pa,
        t.area_m2,
        t.turbo_decay,
        inputs.mode,
        inputs.setpoint_rpm,
        inputs.load_torque_nm,
        speed_noise,
        flange_noise,
        inputs.throttle_cmd_deg.copy(),
        out,
        scalars,
        np.asarray(sched.throttle_deg, dtype=float),
        gains,
        sched.rule == "extrapolate",
        controller.kind == "gain_scheduled_dob_measured",
        filt_b,
        filt_a,
        np.zeros_like(filt_b),
        filt_n,
        np.zeros((len(obs), max(int(delay_n.max(initial=0)), 1))),
        delay_n,
        np.ascontiguousarray(table[0], dtype=float),
        np.ascontiguousarray(table[1], dtype=float),
    )
    status, reason, trip = status_of(code, out[:, done - 1] if done else np.zeros(L.N_CHANNELS))
    return result_from_block(out[:, :done], status, reason, trip)
