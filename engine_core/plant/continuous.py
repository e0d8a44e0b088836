"""The bench loop in dyno speed mode as a continuous-time python-control system.

This is the loop as a controls engineer would model it in python-control: the engine
air path, the DC-motor armature and the shaft as ODEs, the dyno PI (with back-emf bias)
as a continuous integrator, simulated by ``control.input_output_response`` (which
integrates with ``scipy.integrate.solve_ivp``).  It uses the same engine relations and
tables as the fast kernel; it differs from it where a plain ODE has to:

* the dyno PI is continuous (the kernel's is digital, zero-order hold at 1 kHz);
* the speed-dependent induction-to-power delay is a second-order Padé approximation,
  ``(1 - sT/2 + (sT)^2/12) / (1 + sT/2 + (sT)^2/12)`` with ``T = dtheta / (6 N)``;
* the exhaust-pressure loop is solved exactly (the kernel lags it by one period).

``bench/bench_plant.py`` uses it as the python-control peer of the simulator, and
``control.linearize`` on it gives the plant's linearisation at an operating point.
No limits, noise or fuel cut: it is valid inside the dyno's envelope.
"""

from __future__ import annotations

import control as ct
import numpy as np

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
    throttle_flow,
    turbo_time_constant_s,
)
from engine_core.units import RPM_PER_RAD_S

#: State names of :func:`speed_mode_system`, in order.
STATES = (
    "throttle_deg",
    "manifold_pressure_pa",
    "boost_pressure_pa",
    "dyno_current_a",
    "speed_rad_s",
    "pi_integral_rad",
    "delay_q",
    "delay_q_rate",
)


def speed_mode_system(bench: Bench) -> tuple[ct.NonlinearIOSystem, np.ndarray]:
    """The loop of ``bench`` as a continuous ``nlsys`` and its initial state.

    Inputs are ``throttle_cmd_deg`` and ``setpoint_rpm``; outputs ``speed_rpm`` and
    ``engine_torque_nm``.  The initial state is the bench's current (steady) state.
    """
    t_ = bench.tables
    c = t_.constants
    p = bench.params
    d, sh = p.dyno, p.shaft
    tau_th = p.engine.throttle_time_constant_s
    rpm0, drpm = c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]

    def engine(x: np.ndarray) -> tuple[float, float, float, float, float]:
        """Throttle flow, cylinder flow, exhaust flow, fuel per rad and the Padé delay [s]."""
        a, p_im, p_ic, _, w = x[:5]
        rpm = w * RPM_PER_RAD_S
        k_cyl = cylinder_flow_gain(table_lookup(t_.c_ev, rpm, rpm0, drpm), w, c)
        area = table_lookup(t_.area_m2, a, 0.0, c[L.C_THR_MAX_DEG] / (len(t_.area_m2) - 1))
        w_th = throttle_flow(area, p_ic, p_im, c[L.C_SQRT_RT_IC], t_.psi)[0]
        w_exh = w_cyl = 0.0
        for _ in range(30):  # the p_em <-> W_exh loop, exactly
            p_em = exhaust_pressure_pa(w_exh, p_ic, c)
            w_cyl = cylinder_flow(p_im, p_em, k_cyl, c[L.C_RC], c[L.C_RESID_EXP])[0]
            new = w_cyl + fuel_per_rad_kg(w_cyl, w, c) * w  # exhaust = air + fuel, as the kernel
            if abs(new - w_exh) < 1e-16:
                break
            w_exh = new
        return w_th, w_cyl, w_exh, fuel_per_rad_kg(w_cyl, w, c), induction_delay_s(rpm, c)

    def torque(x: np.ndarray, fuel_per_rad: float, w_exh: float, delay_s: float) -> float:
        fuel_delayed = fuel_per_rad - 12.0 / delay_s * x[7]
        w = x[4]
        return float(
            brake_torque(
                fuel_delayed,
                x[1],
                exhaust_pressure_pa(w_exh, x[2], c),
                w,
                table_lookup(t_.friction_base_pa, w * RPM_PER_RAD_S, rpm0, drpm),
                c[L.C_Q_LHV_ETA],
                c[L.C_TORQUE_PER_PA],
                c[L.C_FRIC_BMEP_COEF],
            )[0]
        )

    def update(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        a, _, p_ic, i, w, z, q, q_rate = x
        cmd = min(max(u[0], 0.0), c[L.C_THR_MAX_DEG])
        e = u[1] / RPM_PER_RAD_S - w
        w_th, w_cyl, w_exh, fuel, delay_s = engine(x)
        t_e = torque(x, fuel, w_exh, delay_s)
        v = min(max(d.back_emf_constant_v_per_rad_s * w + c[L.C_KP] * e + c[L.C_KI] * z, -d.bus_voltage_v), d.bus_voltage_v)
        p_ic_ss = boost_target_pa(cmd, table_lookup(t_.boost_pa, w * RPM_PER_RAD_S, rpm0, drpm), w_th, c)
        tau_tc = turbo_time_constant_s(w_exh, c)
        return np.array(
            [
                (cmd - a) / tau_th,
                c[L.C_MANIFOLD_GAIN] * (w_th - w_cyl),
                (p_ic_ss - p_ic) / tau_tc,
                (v - d.armature_resistance_ohm * i - d.back_emf_constant_v_per_rad_s * w) / d.armature_inductance_h,
                (t_e + d.torque_constant_nm_per_a * i - sh.friction_nms_per_rad * w) / sh.inertia_kgm2,
                e,
                q_rate,
                fuel - 6.0 / delay_s * q_rate - 12.0 / delay_s**2 * q,
            ]
        )

    def output(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        _, _, w_exh, fuel, delay_s = engine(x)
        return np.array([x[4] * RPM_PER_RAD_S, torque(x, fuel, w_exh, delay_s)])

    s = bench.state
    x0 = np.array(
        [s[L.S_THROTTLE_DEG], s[L.S_P_IM_PA], s[L.S_P_IC_PA], s[L.S_CURRENT_A], s[L.S_SPEED_RAD_S], s[L.S_INTEGRAL_RAD], 0.0, 0.0]
    )
    _, _, _, fuel0, delay0 = engine(x0)
    x0[6] = fuel0 * delay0**2 / 12.0  # the Padé filter in steady state passes fuel0 through
    system = ct.nlsys(
        update,
        output,
        inputs=("throttle_cmd_deg", "setpoint_rpm"),
        outputs=("speed_rpm", "engine_torque_nm"),
        states=STATES,
        name="bench_speed_mode",
    )
    return system, x0
