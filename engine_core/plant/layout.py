"""Index layout of the flat arrays the compiled kernel works on.

The kernel takes one float64 constants vector, one state vector and writes one
``(n_steps, N_CHANNELS)`` output block, so a step allocates nothing.  The names below
are the single source of truth for those indices; :data:`CHANNELS` also gives each
result channel its unit.
"""

from __future__ import annotations

# --- constants vector -------------------------------------------------------------
(
    C_DT_S,
    C_VD_M3,
    C_RC,
    C_RT_IM,
    C_SQRT_RT_IC,
    C_P_AMB,
    C_MANIFOLD_GAIN,  # R*T_im/V_im
    C_THR_D,
    C_THR_PHI0,
    C_THR_CD,
    C_THR_LEAK,
    C_ETC_DECAY,  # exp(-dt/tau_th)
    C_RESID_EXP,  # 1/1.3
    C_AFS_LAMBDA,
    C_Q_LHV_ETA,  # q_lhv * eta_ig
    C_IND_DEG,
    C_TORQUE_PER_PA,  # Vd / (4 pi)
    C_FRIC_BMEP_COEF,  # xi_aux * 0.0215 * sqrt(0.075/B)
    C_BOOST_A0,
    C_BOOST_A1,
    C_TAU_TC0,
    C_W_TC0,
    C_TAU_TC_MIN,
    C_TAU_TC_MAX,
    C_K_LOSS,
    C_PEM_OFFSET,
    C_PEM_PER_FLOW,
    C_PEM_BOOST,
    C_FUEL_CUT_RPM,
    C_FUEL_RESUME_RPM,
    C_KT,
    C_KE,
    C_R,
    C_VBUS,
    C_IMAX,
    C_J,
    C_B,
    C_KP,
    C_KI,
    C_PHI_II,
    C_PHI_IW,
    C_PHI_WI,
    C_PHI_WW,
    C_GAM_IV,
    C_GAM_IT,
    C_GAM_WV,
    C_GAM_WT,
    C_OFF_DECAY,  # exp(-B dt / J)
    C_OFF_GAIN,  # (1 - exp(-B dt/J)) / B
    C_SP_RATE_RAD_S2,
    C_WARN_RPM,
    C_TRIP_RPM,
    C_QUANT_RPM,
    C_FLANGE_J,
    C_FLANGE_ALPHA,
    C_TAB_RPM0,
    C_TAB_DRPM,
    C_THR_MAX_DEG,
    C_MAX_DELAY_S,
    N_CONSTANTS,
) = range(60)

# --- state vector -----------------------------------------------------------------
(
    S_THROTTLE_DEG,
    S_P_IM_PA,
    S_P_IC_PA,
    S_CURRENT_A,
    S_SPEED_RAD_S,
    S_INTEGRAL_RAD,
    S_SETPOINT_RAD_S,
    S_EXHAUST_FLOW_KG_S,
    S_FUEL_CUT,
    S_STEP,  # control periods since the start; time = step * dt
    S_FLANGE_NM,
    S_PREV_MODE,
    S_BUF_INDEX,
    N_STATES,
) = range(14)

# --- dyno modes -------------------------------------------------------------------
MODE_OFF, MODE_SPEED, MODE_TORQUE = 0, 1, 2
MODE_NAMES = {"off": MODE_OFF, "speed": MODE_SPEED, "torque": MODE_TORQUE}

# --- per-sample flags (bitmask stored in the ``flags`` channel) -------------------
FLAG_OVERSPEED_WARNING = 1
FLAG_VOLTAGE_CLAMP = 2
FLAG_CURRENT_CLAMP = 4
FLAG_FUEL_CUT = 8
FLAG_TRIP = 16

# --- kernel return codes ----------------------------------------------------------
CODE_OK, CODE_TRIPPED, CODE_NONFINITE = 0, 1, 2

# --- output channels, (name, unit) ------------------------------------------------
CHANNELS: tuple[tuple[str, str], ...] = (
    ("time_s", "s"),
    ("speed_rpm", "rpm"),
    ("speed_measured_rpm", "rpm"),
    ("speed_setpoint_rpm", "rpm"),
    ("speed_error_rpm", "rpm"),
    ("throttle_command_deg", "deg"),
    ("throttle_deg", "deg"),
    ("engine_torque_nm", "Nm"),
    ("indicated_torque_nm", "Nm"),
    ("pumping_torque_nm", "Nm"),
    ("friction_torque_nm", "Nm"),
    ("dyno_torque_nm", "Nm"),
    ("dyno_current_a", "A"),
    ("dyno_voltage_v", "V"),
    ("dyno_control_voltage_v", "V"),
    ("dyno_voltage_demand_v", "V"),  # what the dyno's controller asks for, before the bus and current clamps
    ("manifold_pressure_kpa", "kPa"),
    ("boost_pressure_kpa", "kPa"),
    ("exhaust_pressure_kpa", "kPa"),
    ("throttle_air_flow_gps", "g/s"),
    ("cylinder_air_flow_gps", "g/s"),
    ("load_torque_nm", "Nm"),
    ("torque_flange_nm", "Nm"),
    ("dyno_mode", "-"),
    ("flags", "-"),
)
N_CHANNELS = len(CHANNELS)
CHANNEL_INDEX = {name: k for k, (name, _) in enumerate(CHANNELS)}
CHANNEL_UNITS = dict(CHANNELS)
(
    O_TIME,
    O_SPEED,
    O_SPEED_MEAS,
    O_SETPOINT,
    O_SPEED_ERR,
    O_THR_CMD,
    O_THR,
    O_TORQUE,
    O_T_IND,
    O_T_PUMP,
    O_T_FRIC,
    O_T_DYNO,
    O_CURRENT,
    O_VOLTAGE,
    O_V_CTRL,
    O_V_DEMAND,
    O_P_IM,
    O_P_IC,
    O_P_EM,
    O_W_TH,
    O_W_CYL,
    O_LOAD,
    O_FLANGE,
    O_MODE,
    O_FLAGS,
) = range(N_CHANNELS)

#: Length of the fuel-transport ring buffer (samples at the control rate).
DELAY_BUFFER_LEN = 1024
