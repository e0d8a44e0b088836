"""The compiled fixed-rate bench step loop (engine + DC dyno + shaft + dyno PI + limits).

One call advances the bench over as many control periods as the input arrays are long
and writes one output row per period.  Everything is flat float arithmetic on
preallocated arrays (see :mod:`engine_core.plant.layout`), so a step allocates nothing.
``run_kernel.py_func`` is the same source uncompiled; both give bit-identical results.

Discretisation (plant.md §4d)
-----------------------------
* Armature current and shaft speed: exact zero-order-hold discretisation of the linear
  part, ``[i, w]+ = Phi [i, w] + Gamma [V, T_e]``, with V and T_e held over the period.
* Throttle actuator: exact first-order lag solution.
* Manifold pressure: two linearly implicit midpoint sub-steps per period,
  ``p+ = p + h f / (1 - h/2 df/dp)``, second order and A-stable, so the fast throttle
  eigenvalue near Pi -> 1 (about -4700 1/s at WOT) needs no small step.
* Boost pressure: exact first-order lag with the flow-dependent turbo time constant.
* Expensive smooth functions of one variable (throttle area vs angle, the turbo lag's
  per-period decay vs exhaust flow, Psi, speed tables) are tabulated on fine uniform
  grids and interpolated linearly; their errors are tested against the exact forms.
* Induction-to-power delay: ring buffer of fuel per crank radian at the control rate,
  read with linear interpolation at ``t - dtheta_ip / (6 N)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
)
from engine_core.plant.layout import (
    C_DT_S,
    C_ETC_DECAY,
    C_FLANGE_ALPHA,
    C_FLANGE_J,
    C_FRIC_BMEP_COEF,
    C_FUEL_CUT_RPM,
    C_FUEL_RESUME_RPM,
    C_GAM_IT,
    C_GAM_IV,
    C_GAM_WT,
    C_GAM_WV,
    C_IMAX,
    C_KE,
    C_KI,
    C_KP,
    C_KT,
    C_MANIFOLD_GAIN,
    C_OFF_DECAY,
    C_OFF_GAIN,
    C_PHI_II,
    C_PHI_IW,
    C_PHI_WI,
    C_PHI_WW,
    C_Q_LHV_ETA,
    C_QUANT_RPM,
    C_R,
    C_RC,
    C_RESID_EXP,
    C_SP_RATE_RAD_S2,
    C_SQRT_RT_IC,
    C_TAB_DRPM,
    C_TAB_RPM0,
    C_THR_MAX_DEG,
    C_TORQUE_PER_PA,
    C_TRIP_RPM,
    C_VBUS,
    C_WARN_RPM,
    CODE_NONFINITE,
    CODE_OK,
    CODE_TRIPPED,
    FLAG_CURRENT_CLAMP,
    FLAG_FUEL_CUT,
    FLAG_OVERSPEED_WARNING,
    FLAG_TRIP,
    FLAG_VOLTAGE_CLAMP,
    MODE_OFF,
    MODE_SPEED,
    MODE_TORQUE,
    O_CURRENT,
    O_FLAGS,
    O_FLANGE,
    O_LOAD,
    O_MODE,
    O_P_EM,
    O_P_IC,
    O_P_IM,
    O_SETPOINT,
    O_SPEED,
    O_SPEED_ERR,
    O_SPEED_MEAS,
    O_T_DYNO,
    O_T_FRIC,
    O_T_IND,
    O_T_PUMP,
    O_THR,
    O_THR_CMD,
    O_TIME,
    O_TORQUE,
    O_V_CTRL,
    O_V_DEMAND,
    O_VOLTAGE,
    O_W_CYL,
    O_W_TH,
    S_BUF_INDEX,
    S_CURRENT_A,
    S_EXHAUST_FLOW_KG_S,
    S_FLANGE_NM,
    S_FUEL_CUT,
    S_INTEGRAL_RAD,
    S_P_IC_PA,
    S_P_IM_PA,
    S_PREV_MODE,
    S_SETPOINT_RAD_S,
    S_SPEED_RAD_S,
    S_STEP,
    S_THROTTLE_DEG,
)
from engine_core.units import RPM_PER_RAD_S

#: Grid step of the turbo-lag decay table over exhaust flow [kg/s].
TURBO_TABLE_STEP_KG_S = 1e-4


@njit(cache=True, error_model="numpy")
def _manifold_rate(
    p_im: float,
    p_ic: float,
    area: float,
    p_em: float,
    k_cyl: float,
    c: np.ndarray,
    psi_tab: np.ndarray,
) -> tuple[float, float]:
    """dp_im/dt [Pa/s] and its derivative with respect to p_im [1/s]."""
    w_th, dw_th = throttle_flow(area, p_ic, p_im, c[C_SQRT_RT_IC], psi_tab)
    w_cyl, dw_cyl = cylinder_flow(p_im, p_em, k_cyl, c[C_RC], c[C_RESID_EXP])
    g = c[C_MANIFOLD_GAIN]
    return g * (w_th - w_cyl), g * (dw_th - dw_cyl)


@njit(cache=True, error_model="numpy")
def run_kernel(
    state: np.ndarray,
    buf: np.ndarray,
    c: np.ndarray,
    psi_tab: np.ndarray,
    cev_tab: np.ndarray,
    boost_tab: np.ndarray,
    fric_tab: np.ndarray,
    area_tab: np.ndarray,
    turbo_decay_tab: np.ndarray,
    throttle_cmd_deg: np.ndarray,
    mode: np.ndarray,
    setpoint_rpm: np.ndarray,
    load_nm: np.ndarray,
    speed_noise_rpm: np.ndarray,
    flange_noise_nm: np.ndarray,
    out: np.ndarray,
    offset: int,
) -> tuple[int, int]:
    """Advance the bench ``len(throttle_cmd_deg)`` control periods in place.

    ``out`` is channel-major, ``(N_CHANNELS, n_total)``; period ``k`` is written to column
    ``offset + k``, so a whole run fills one array and each channel is a contiguous row.

    Returns
    -------
    n_done, code
        Samples written and a ``CODE_*`` status.  On a trip the tripping sample is
        written and the loop stops; on a non-finite state nothing more is written.
    """
    n = throttle_cmd_deg.shape[0]
    dt = c[C_DT_S]
    h = 0.5 * dt
    mask = buf.shape[0] - 1  # the buffer length is a power of two
    area_step = c[C_THR_MAX_DEG] / (area_tab.shape[0] - 1)
    rpm0 = c[C_TAB_RPM0]
    drpm = c[C_TAB_DRPM]
    decay = c[C_ETC_DECAY]
    decay_q1 = math.sqrt(math.sqrt(decay))
    decay_q3 = decay_q1 * decay_q1 * decay_q1
    for k in range(n):
        a = state[S_THROTTLE_DEG]
        p_im = state[S_P_IM_PA]
        p_ic = state[S_P_IC_PA]
        cur = state[S_CURRENT_A]
        w = state[S_SPEED_RAD_S]
        if not (
            math.isfinite(a)
            and math.isfinite(p_im)
            and math.isfinite(p_ic)
            and math.isfinite(cur)
            and math.isfinite(w)
            and p_im > 0.0
            and p_ic > 0.0
        ):
            return k, CODE_NONFINITE
        rpm = w * RPM_PER_RAD_S
        meas_rpm = rpm + speed_noise_rpm[k]
        if c[C_QUANT_RPM] > 0.0:
            meas_rpm = math.floor(meas_rpm / c[C_QUANT_RPM] + 0.5) * c[C_QUANT_RPM]
        w_m = meas_rpm / RPM_PER_RAD_S
        flags = 0
        tripped = meas_rpm > c[C_TRIP_RPM]
        if meas_rpm > c[C_WARN_RPM]:
            flags |= FLAG_OVERSPEED_WARNING
        fuel_cut = state[S_FUEL_CUT]
        if rpm > c[C_FUEL_CUT_RPM]:
            fuel_cut = 1.0
        elif rpm < c[C_FUEL_RESUME_RPM]:
            fuel_cut = 0.0
        if tripped:
            fuel_cut = 1.0
            flags |= FLAG_TRIP
        if fuel_cut > 0.0:
            flags |= FLAG_FUEL_CUT

        # Dyno setpoint: bumpless entry into speed mode, then rate limit.
        m = mode[k]
        integ = state[S_INTEGRAL_RAD]
        sp = state[S_SETPOINT_RAD_S]
        if m == MODE_SPEED and int(state[S_PREV_MODE]) != MODE_SPEED:
            sp = w_m
            integ = c[C_R] * cur / c[C_KI] if c[C_KI] > 0.0 else 0.0
        target = setpoint_rpm[k] / RPM_PER_RAD_S
        max_step = c[C_SP_RATE_RAD_S2] * dt
        if max_step > 0.0:
            sp += min(max(target - sp, -max_step), max_step)
        else:
            sp = target

        # Engine algebra at the start of the period.
        w_exh = state[S_EXHAUST_FLOW_KG_S]
        p_em = exhaust_pressure_pa(w_exh, p_ic, c)
        area = table_lookup(area_tab, a, 0.0, area_step)
        w_th, _ = throttle_flow(area, p_ic, p_im, c[C_SQRT_RT_IC], psi_tab)
        k_cyl = cylinder_flow_gain(table_lookup(cev_tab, rpm, rpm0, drpm), w, c)
        w_cyl, _ = cylinder_flow(p_im, p_em, k_cyl, c[C_RC], c[C_RESID_EXP])
        fuel_per_rad = fuel_per_rad_kg(w_cyl, w, c) if fuel_cut == 0.0 else 0.0
        widx = int(state[S_BUF_INDEX])
        buf[widx] = fuel_per_rad
        delay_s = induction_delay_s(rpm, c)
        pos = widx - delay_s / dt
        j0 = math.floor(pos)
        frac = pos - j0
        i0 = int(j0) & mask
        i1 = (i0 + 1) & mask
        fuel_delayed = buf[i0] + frac * (buf[i1] - buf[i0])
        t_e, t_ind, t_pump, t_fric = brake_torque(
            fuel_delayed,
            p_im,
            p_em,
            w,
            table_lookup(fric_tab, rpm, rpm0, drpm),
            c[C_Q_LHV_ETA],
            c[C_TORQUE_PER_PA],
            c[C_FRIC_BMEP_COEF],
        )

        # Dyno drive: PI speed control with back-emf bias, or torque control, or off.
        t_cmd = load_nm[k]
        e = sp - w_m
        integ_new = integ
        if m == MODE_SPEED:
            integ_new = integ + e * dt
            v_req = c[C_KE] * w_m + c[C_KP] * e + c[C_KI] * integ_new
        elif m == MODE_TORQUE:
            v_req = c[C_KE] * w_m - c[C_R] * t_cmd / c[C_KT]
        else:
            v_req = 0.0
        if m != MODE_OFF:
            vbus = c[C_VBUS]
            v = min(max(v_req, -vbus), vbus)
            free_i = c[C_PHI_II] * cur + c[C_PHI_IW] * w + c[C_GAM_IT] * t_e
            i_next = free_i + c[C_GAM_IV] * v
            if i_next > c[C_IMAX]:
                v = (c[C_IMAX] - free_i) / c[C_GAM_IV]
                flags |= FLAG_CURRENT_CLAMP
            elif i_next < -c[C_IMAX]:
                v = (-c[C_IMAX] - free_i) / c[C_GAM_IV]
                flags |= FLAG_CURRENT_CLAMP
            if v > vbus or v < -vbus:
                v = min(max(v, -vbus), vbus)
                flags |= FLAG_VOLTAGE_CLAMP
            elif v_req > vbus or v_req < -vbus:
                flags |= FLAG_VOLTAGE_CLAMP
            if m == MODE_SPEED and v != v_req and e * (v_req - v) > 0.0:
                integ_new = integ  # conditional integration (anti-windup)
            i_next = free_i + c[C_GAM_IV] * v
            w_next = c[C_PHI_WI] * cur + c[C_PHI_WW] * w + c[C_GAM_WV] * v + c[C_GAM_WT] * t_e
        else:
            v = 0.0
            i_next = 0.0
            w_next = c[C_OFF_DECAY] * w + c[C_OFF_GAIN] * t_e

        # Air path over the period.
        cmd = min(max(throttle_cmd_deg[k], 0.0), c[C_THR_MAX_DEG])
        if tripped:
            cmd = 0.0
        a_q1 = cmd + (a - cmd) * decay_q1
        a_q3 = cmd + (a - cmd) * decay_q3
        a_next = cmd + (a - cmd) * decay
        area1 = table_lookup(area_tab, a_q1, 0.0, area_step)
        f1, j1 = _manifold_rate(p_im, p_ic, area1, p_em, k_cyl, c, psi_tab)
        p_mid = p_im + h * f1 / (1.0 - 0.5 * h * min(j1, 0.0))
        area3 = table_lookup(area_tab, a_q3, 0.0, area_step)
        f3, j3 = _manifold_rate(p_mid, p_ic, area3, p_em, k_cyl, c, psi_tab)
        p_im_next = p_mid + h * f3 / (1.0 - 0.5 * h * min(j3, 0.0))
        p_ic_ss = boost_target_pa(cmd, table_lookup(boost_tab, rpm, rpm0, drpm), w_th, c)
        w_exh_next = w_cyl + fuel_per_rad * w
        p_ic_next = p_ic_ss + (p_ic - p_ic_ss) * table_lookup(turbo_decay_tab, w_exh_next, 0.0, TURBO_TABLE_STEP_KG_S)

        flange_raw = t_e - c[C_FLANGE_J] * (w_next - w) / dt
        flange = state[S_FLANGE_NM] + c[C_FLANGE_ALPHA] * (flange_raw - state[S_FLANGE_NM])

        col = offset + k
        out[O_TIME, col] = state[S_STEP] * dt
        out[O_SPEED, col] = rpm
        out[O_SPEED_MEAS, col] = meas_rpm
        out[O_SETPOINT, col] = sp * RPM_PER_RAD_S
        out[O_SPEED_ERR, col] = (sp - w_m) * RPM_PER_RAD_S
        out[O_THR_CMD, col] = cmd
        out[O_THR, col] = a
        out[O_TORQUE, col] = t_e
        out[O_T_IND, col] = t_ind
        out[O_T_PUMP, col] = t_pump
        out[O_T_FRIC, col] = t_fric
        out[O_T_DYNO, col] = -c[C_KT] * cur
        out[O_CURRENT, col] = cur
        out[O_VOLTAGE, col] = v
        out[O_V_CTRL, col] = v - c[C_KE] * w_m if m != MODE_OFF else 0.0
        out[O_V_DEMAND, col] = v_req
        out[O_P_IM, col] = p_im * 1e-3
        out[O_P_IC, col] = p_ic * 1e-3
        out[O_P_EM, col] = p_em * 1e-3
        out[O_W_TH, col] = w_th * 1e3
        out[O_W_CYL, col] = w_cyl * 1e3
        out[O_LOAD, col] = t_cmd if m == MODE_TORQUE else 0.0
        out[O_FLANGE, col] = flange + flange_noise_nm[k]
        out[O_MODE, col] = m
        out[O_FLAGS, col] = flags
        state[S_FUEL_CUT] = fuel_cut
        if tripped:
            state[S_PREV_MODE] = m
            return k + 1, CODE_TRIPPED

        state[S_THROTTLE_DEG] = a_next
        state[S_P_IM_PA] = p_im_next
        state[S_P_IC_PA] = p_ic_next
        state[S_CURRENT_A] = i_next
        state[S_SPEED_RAD_S] = w_next
        state[S_INTEGRAL_RAD] = integ_new
        state[S_SETPOINT_RAD_S] = sp
        state[S_EXHAUST_FLOW_KG_S] = w_exh_next
        state[S_STEP] += 1.0
        state[S_FLANGE_NM] = flange
        state[S_PREV_MODE] = m
        state[S_BUF_INDEX] = (widx + 1) & mask
    return n, CODE_OK
