"""Slow reference integration of the bench, for checking the fast kernel.

The same engine relations and tables as the kernel, integrated as a continuous ODE with
``scipy.integrate.solve_ivp`` (Radau, tight tolerances) over each control period, with
the dyno drive voltage and the throttle command held (zero-order hold) as a digital
controller holds them.  The exhaust-pressure algebraic loop is solved exactly, the fuel
transport delay continuously (method of steps on a dense fuel history).  Speed mode
only; no noise; roughly 10^4 times slower than the kernel.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from engine_core.plant import layout as L
from engine_core.plant.bench import Bench
from engine_core.plant.engine import (
    boost_target_pa,
    brake_torque,
    cylinder_flow,
    cylinder_flow_gain,
    exhaust_pressure_pa,
    fuel_per_rad_kg,
    induction_delay_s,
    table_lookup,
    throttle_area_m2,
    throttle_flow,
    turbo_time_constant_s,
)
from engine_core.units import RPM_PER_RAD_S


def reference_speed_mode(
    bench: Bench, throttle_cmd_deg: np.ndarray, setpoint_rpm: float, rtol: float = 1e-9
) -> dict[str, np.ndarray]:
    """Integrate the bench in dyno speed mode from its current state.

    Returns
    -------
    dict
        ``time_s``, ``speed_rpm``, ``manifold_pressure_kpa``, ``engine_torque_nm``,
        ``dyno_current_a`` sampled at the start of each control period, like the kernel.
    """
    t_ = bench.tables
    c = t_.constants
    dt = c[L.C_DT_S]
    s = bench.state
    tau_th = bench.params.engine.throttle_time_constant_s
    d = bench.params.dyno
    sh = bench.params.shaft
    # Fuel history (time, fuel per rad) before the start: the kernel's buffer, oldest first.
    nbuf = len(bench.buffer)
    idx = int(s[L.S_BUF_INDEX])
    hist_fuel = [float(bench.buffer[(idx + j) % nbuf]) for j in range(nbuf)]
    t_start = float(s[L.S_STEP]) * dt
    hist_t = [t_start - (nbuf - j) * dt for j in range(nbuf)]

    def algebra(a: float, p_im: float, p_ic: float, w: float) -> tuple[float, float, float, float]:
        rpm = w * RPM_PER_RAD_S
        k_cyl = cylinder_flow_gain(table_lookup(t_.c_ev, rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]), w, c)
        area = throttle_area_m2(a, c[L.C_THR_D], c[L.C_THR_PHI0], c[L.C_THR_CD], c[L.C_THR_LEAK])
        w_th = throttle_flow(area, p_ic, p_im, c[L.C_SQRT_RT_IC], t_.psi)[0]
        w_exh = 0.0
        for _ in range(30):  # exact solution of the p_em <-> W_exh loop
            p_em = exhaust_pressure_pa(w_exh, p_ic, c)
            w_cyl = cylinder_flow(p_im, p_em, k_cyl, c[L.C_RC], c[L.C_RESID_EXP])[0]
            new = w_cyl + fuel_per_rad_kg(w_cyl, w, c) * w  # exhaust = air + fuel, as the kernel
            if abs(new - w_exh) < 1e-16:
                break
            w_exh = new
        return w_th, w_cyl, w_exh, p_em

    def fuel_delayed(t: float, w: float, ht: np.ndarray, hf: np.ndarray) -> float:
        rpm = w * RPM_PER_RAD_S
        delay = induction_delay_s(rpm, c)
        return float(np.interp(t - delay, ht, hf))

    def torque(t: float, x: np.ndarray, ht: np.ndarray, hf: np.ndarray) -> float:
        a, p_im, p_ic, _, w = x
        _, _, _, p_em = algebra(a, p_im, p_ic, w)
        rpm = w * RPM_PER_RAD_S
        return float(
            brake_torque(
                fuel_delayed(t, w, ht, hf),
                p_im,
                p_em,
                w,
                table_lookup(t_.friction_base_pa, rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]),
                c[L.C_Q_LHV_ETA],
                c[L.C_TORQUE_PER_PA],
                c[L.C_FRIC_BMEP_COEF],
            )[0]
        )

    x = np.array([s[L.S_THROTTLE_DEG], s[L.S_P_IM_PA], s[L.S_P_IC_PA], s[L.S_CURRENT_A], s[L.S_SPEED_RAD_S]])
    integ = float(s[L.S_INTEGRAL_RAD])
    sp = setpoint_rpm / RPM_PER_RAD_S
    n = len(throttle_cmd_deg)
    out = {k: np.empty(n) for k in ("time_s", "speed_rpm", "manifold_pressure_kpa", "engine_torque_nm", "dyno_current_a")}
    for k in range(n):
        t0 = t_start + k * dt
        ht, hf = np.asarray(hist_t), np.asarray(hist_fuel)
        e = sp - x[4]
        integ += e * dt
        v = min(
            max(d.back_emf_constant_v_per_rad_s * x[4] + c[L.C_KP] * e + c[L.C_KI] * integ, -d.bus_voltage_v), d.bus_voltage_v
        )
        cmd = float(np.clip(throttle_cmd_deg[k], 0.0, c[L.C_THR_MAX_DEG]))
        out["time_s"][k] = t0
        out["speed_rpm"][k] = x[4] * RPM_PER_RAD_S
        out["manifold_pressure_kpa"][k] = x[1] * 1e-3
        out["engine_torque_nm"][k] = torque(t0, x, ht, hf)
        out["dyno_current_a"][k] = x[3]

        def rhs(t: float, y: np.ndarray, cmd: float = cmd, v: float = v, ht: np.ndarray = ht, hf: np.ndarray = hf) -> list[float]:
            a, p_im, p_ic, i, w = y
            w_th, w_cyl, w_exh, _ = algebra(a, p_im, p_ic, w)
            rpm = w * RPM_PER_RAD_S
            p_ic_ss = boost_target_pa(cmd, table_lookup(t_.boost_pa, rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]), w_th, c)
            tau_tc = turbo_time_constant_s(w_exh, c)
            t_e = torque(t, y, ht, hf)
            return [
                (cmd - a) / tau_th,
                c[L.C_MANIFOLD_GAIN] * (w_th - w_cyl),
                (p_ic_ss - p_ic) / tau_tc,
                (v - d.armature_resistance_ohm * i - d.back_emf_constant_v_per_rad_s * w) / d.armature_inductance_h,
                (t_e + d.torque_constant_nm_per_a * i - sh.friction_nms_per_rad * w) / sh.inertia_kgm2,
            ]

        sol = solve_ivp(rhs, (t0, t0 + dt), x, method="Radau", rtol=rtol, atol=[1e-9, 1e-4, 1e-4, 1e-7, 1e-9], dense_output=True)
        for tt in np.linspace(t0, t0 + dt, 5)[1:]:
            y = sol.sol(tt)
            _w_th, w_cyl, _, _ = algebra(y[0], y[1], y[2], y[4])
            hist_t.append(float(tt))
            hist_fuel.append(fuel_per_rad_kg(w_cyl, y[4], c))
        x = sol.y[:, -1]
    return out
