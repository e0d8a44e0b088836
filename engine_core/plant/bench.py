"""The assembled bench: parameters -> kernel constants, steady-state start, stepping.

:class:`Bench` owns the kernel's state vector, fuel-delay buffer and seeded noise
streams, and advances them in chunks.  Batch runs, live sessions and external
controllers all drive it through :meth:`Bench.advance`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from engine_core.plant import layout as L
from engine_core.plant.engine import (
    boost_target_pa,
    brake_torque,
    cylinder_flow,
    cylinder_flow_gain,
    exhaust_pressure_pa,
    fuel_per_rad_kg,
    psi_table,
    table_lookup,
    throttle_area_m2,
    throttle_flow,
    turbo_time_constant_s,
)
from engine_core.plant.kernel import TURBO_TABLE_STEP_KG_S, run_kernel
from engine_core.plant.params import BenchParams, LimitParams, SensorParams
from engine_core.units import CONTROL_PERIOD_S, RPM_PER_RAD_S

#: Fixed control rate of the bench [s].
#: Uniform speed grid of the kernel's speed tables [rpm].
TABLE_RPM0, TABLE_DRPM, TABLE_N = 0.0, 10.0, 1001
#: Throttle-area table points over 0..(90 - phi0) deg (0.005 deg apart).
AREA_TABLE_N = 14_801
#: Turbo-lag decay table points over exhaust flow 0..0.4 kg/s.
TURBO_TABLE_N = 4_001
#: Longest induction-to-power delay the buffer holds [s] (reached below 60 rpm at 360 deg).
MAX_DELAY_S = 0.9 * L.DELAY_BUFFER_LEN * CONTROL_PERIOD_S


@dataclass(frozen=True)
class KernelTables:
    """Constants vector and lookup tables handed to the compiled kernel."""

    constants: np.ndarray
    psi: np.ndarray
    c_ev: np.ndarray
    boost_pa: np.ndarray
    friction_base_pa: np.ndarray
    area_m2: np.ndarray
    turbo_decay: np.ndarray


def friction_base_pa(params: BenchParams, speed_rpm: np.ndarray) -> np.ndarray:
    """Speed part of FMEP [Pa]: ``xi_aux (0.464 + 0.0072 Sp^1.8) PI_bl 1e5 sqrt(0.075/B)``."""
    e = params.engine
    piston_speed = 2.0 * e.stroke_m * np.abs(speed_rpm) / 60.0
    return (
        e.aux_friction_factor
        * (0.464 + 0.0072 * piston_speed**1.8)
        * e.boundary_friction_pressure_bar
        * 1e5
        * math.sqrt(0.075 / e.bore_m)
    )


@functools.lru_cache(maxsize=32)
def build_tables(
    params: BenchParams,
    limits: LimitParams,
    sensors: SensorParams,
    setpoint_ramp_rpm_per_s: float = 0.0,
    dt_s: float = CONTROL_PERIOD_S,
) -> KernelTables:
    """Fold the frozen parameter sets into the kernel's constants vector and tables.

    Cached: the arguments are frozen and the returned arrays are never written to.
    """
    e, d, s, k = params.engine, params.dyno, params.shaft, params.controller
    c = np.zeros(L.N_CONSTANTS)
    c[L.C_DT_S] = dt_s
    c[L.C_VD_M3] = e.displacement_m3
    c[L.C_RC] = e.compression_ratio
    c[L.C_RT_IM] = e.gas_constant_j_per_kgk * e.manifold_temperature_k
    c[L.C_SQRT_RT_IC] = math.sqrt(e.gas_constant_j_per_kgk * e.manifold_temperature_k)
    c[L.C_P_AMB] = e.ambient_pressure_pa
    c[L.C_MANIFOLD_GAIN] = e.gas_constant_j_per_kgk * e.manifold_temperature_k / e.manifold_volume_m3
    c[L.C_THR_D] = e.throttle_diameter_m
    c[L.C_THR_PHI0] = e.throttle_closed_angle_deg
    c[L.C_THR_CD] = e.throttle_discharge_coefficient
    c[L.C_THR_LEAK] = e.throttle_leak_area_m2
    c[L.C_ETC_DECAY] = math.exp(-dt_s / e.throttle_time_constant_s) if e.throttle_time_constant_s > 0 else 0.0
    c[L.C_RESID_EXP] = 1.0 / e.residual_gas_exponent
    c[L.C_AFS_LAMBDA] = e.stoich_air_fuel_ratio * e.lambda_
    eta_ig = (1.0 - e.compression_ratio ** (1.0 - e.cylinder_gamma)) * e.combustion_efficiency
    c[L.C_Q_LHV_ETA] = e.fuel_lower_heating_value_j_per_kg * eta_ig
    c[L.C_IND_DEG] = e.induction_to_power_deg
    c[L.C_TORQUE_PER_PA] = e.displacement_m3 / (4.0 * math.pi)
    c[L.C_FRIC_BMEP_COEF] = e.aux_friction_factor * 0.0215 * math.sqrt(0.075 / e.bore_m)
    c[L.C_BOOST_A0] = e.boost_demand_start_deg
    c[L.C_BOOST_A1] = e.boost_demand_full_deg
    c[L.C_TAU_TC0] = e.turbo_time_constant_s
    c[L.C_W_TC0] = e.turbo_reference_flow_kg_per_s
    c[L.C_TAU_TC_MIN] = e.turbo_time_constant_min_s
    c[L.C_TAU_TC_MAX] = e.turbo_time_constant_max_s
    c[L.C_K_LOSS] = e.intake_loss_pa_per_kgps2
    c[L.C_PEM_OFFSET] = e.exhaust_backpressure_offset_pa
    c[L.C_PEM_PER_FLOW] = e.exhaust_backpressure_pa_per_kgps
    c[L.C_PEM_BOOST] = e.exhaust_boost_coupling
    c[L.C_FUEL_CUT_RPM] = e.fuel_cut_speed_rpm
    c[L.C_FUEL_RESUME_RPM] = e.fuel_resume_speed_rpm
    c[L.C_KT] = d.torque_constant_nm_per_a
    c[L.C_KE] = d.back_emf_constant_v_per_rad_s
    c[L.C_R] = d.armature_resistance_ohm
    c[L.C_VBUS] = d.bus_voltage_v
    c[L.C_IMAX] = d.current_limit_a
    c[L.C_J] = s.inertia_kgm2
    c[L.C_B] = s.friction_nms_per_rad
    c[L.C_KP] = k.proportional_v_per_rad_s
    c[L.C_KI] = k.integral_v_per_rad
    phi, gam = armature_shaft_zoh(params, dt_s)
    c[L.C_PHI_II], c[L.C_PHI_IW], c[L.C_PHI_WI], c[L.C_PHI_WW] = phi.ravel()
    c[L.C_GAM_IV], c[L.C_GAM_IT], c[L.C_GAM_WV], c[L.C_GAM_WT] = gam.ravel()
    c[L.C_OFF_DECAY] = math.exp(-s.friction_nms_per_rad * dt_s / s.inertia_kgm2)
    c[L.C_OFF_GAIN] = (1.0 - c[L.C_OFF_DECAY]) / s.friction_nms_per_rad
    c[L.C_SP_RATE_RAD_S2] = setpoint_ramp_rpm_per_s / RPM_PER_RAD_S
    c[L.C_WARN_RPM] = limits.overspeed_warning_rpm
    c[L.C_TRIP_RPM] = limits.overspeed_trip_rpm
    c[L.C_QUANT_RPM] = sensors.speed_quantization_rpm
    c[L.C_FLANGE_J] = sensors.flange_engine_inertia_kgm2
    c[L.C_FLANGE_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * sensors.flange_cutoff_hz * dt_s)
    c[L.C_TAB_RPM0] = TABLE_RPM0
    c[L.C_TAB_DRPM] = TABLE_DRPM
    c[L.C_THR_MAX_DEG] = 90.0 - e.throttle_closed_angle_deg
    c[L.C_MAX_DELAY_S] = MAX_DELAY_S
    grid = TABLE_RPM0 + TABLE_DRPM * np.arange(TABLE_N)
    angles = np.linspace(0.0, c[L.C_THR_MAX_DEG], AREA_TABLE_N)
    flows = TURBO_TABLE_STEP_KG_S * np.arange(TURBO_TABLE_N)
    tau = np.array([turbo_time_constant_s(float(f), c) for f in flows])
    return KernelTables(
        constants=c,
        psi=psi_table(e),
        c_ev=np.interp(grid, e.c_ev_speed_rpm, e.c_ev),
        boost_pa=np.interp(grid, e.boost_speed_rpm, e.boost_max_kpa) * 1e3,
        friction_base_pa=friction_base_pa(params, grid),
        area_m2=np.array(
            [
                throttle_area_m2(
                    float(x),
                    e.throttle_diameter_m,
                    e.throttle_closed_angle_deg,
                    e.throttle_discharge_coefficient,
                    e.throttle_leak_area_m2,
                )
                for x in angles
            ]
        ),
        turbo_decay=np.exp(-dt_s / tau),
    )


def armature_shaft_zoh(params: BenchParams, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of armature current and shaft speed (paper Eq. 2-4).

    Notes
    -----
    ``L di/dt = V - R i - Ke w`` and ``J dw/dt = T_e + Kt i - B w``: the motor
    convention, so the dyno absorbs ``T_dyno = -Kt i`` and brakes with ``i < 0``.  With
    ``x = [i, w]`` and ``u = [V, T_e]``, ``[Phi Gamma] = expm([[A, B], [0, 0]] dt)``.
    """
    d, s = params.dyno, params.shaft
    a = np.array(
        [
            [-d.armature_resistance_ohm / d.armature_inductance_h, -d.back_emf_constant_v_per_rad_s / d.armature_inductance_h],
            [d.torque_constant_nm_per_a / s.inertia_kgm2, -s.friction_nms_per_rad / s.inertia_kgm2],
        ]
    )
    b = np.diag([1.0 / d.armature_inductance_h, 1.0 / s.inertia_kgm2])
    m = np.zeros((4, 4))
    m[:2, :2], m[:2, 2:] = a, b
    em = scipy.linalg.expm(m * dt_s)
    return em[:2, :2].copy(), em[:2, 2:].copy()


@dataclass(frozen=True)
class OperatingPoint:
    """Steady state of the engine at a held speed and throttle."""

    throttle_deg: float
    speed_rpm: float
    manifold_pressure_pa: float
    boost_pressure_pa: float
    exhaust_flow_kg_s: float
    fuel_per_rad_kg: float
    engine_torque_nm: float


def engine_steady_state(params: BenchParams, tables: KernelTables, throttle_deg: float, speed_rpm: float) -> OperatingPoint:
    """Solve the air path for its equilibrium at a held speed (same relations as the kernel)."""
    c = tables.constants
    w = speed_rpm / RPM_PER_RAD_S
    a = min(max(throttle_deg, 0.0), c[L.C_THR_MAX_DEG])
    area = table_lookup(tables.area_m2, a, 0.0, c[L.C_THR_MAX_DEG] / (len(tables.area_m2) - 1))
    k_cyl = cylinder_flow_gain(table_lookup(tables.c_ev, speed_rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]), w, c)
    p_boost = table_lookup(tables.boost_pa, speed_rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM])
    p_ic, w_exh, p_im = c[L.C_P_AMB], 0.01, 0.5 * c[L.C_P_AMB]
    fuel_per_rad = 0.0
    for _ in range(200):
        p_em = exhaust_pressure_pa(w_exh, p_ic, c)

        def balance(p: float, p_ic: float = p_ic, p_em: float = p_em) -> float:
            return float(
                throttle_flow(area, p_ic, p, c[L.C_SQRT_RT_IC], tables.psi)[0]
                - cylinder_flow(p, p_em, k_cyl, c[L.C_RC], c[L.C_RESID_EXP])[0]
            )

        p_im = float(scipy.optimize.brentq(balance, 1.0, p_ic, xtol=1e-9, rtol=1e-14))
        w_th = float(throttle_flow(area, p_ic, p_im, c[L.C_SQRT_RT_IC], tables.psi)[0])
        w_cyl = float(cylinder_flow(p_im, p_em, k_cyl, c[L.C_RC], c[L.C_RESID_EXP])[0])
        fuel_per_rad = fuel_per_rad_kg(w_cyl, w, c)
        w_exh_new = w_cyl + fuel_per_rad * w
        p_ic_new = boost_target_pa(a, p_boost, w_th, c)
        if abs(p_ic_new - p_ic) < 1e-9 and abs(w_exh_new - w_exh) < 1e-15:
            break
        p_ic, w_exh = p_ic_new, w_exh_new
    p_em = exhaust_pressure_pa(w_exh, p_ic, c)
    t_e = brake_torque(
        fuel_per_rad,
        p_im,
        p_em,
        w,
        table_lookup(tables.friction_base_pa, speed_rpm, c[L.C_TAB_RPM0], c[L.C_TAB_DRPM]),
        c[L.C_Q_LHV_ETA],
        c[L.C_TORQUE_PER_PA],
        c[L.C_FRIC_BMEP_COEF],
    )[0]
    return OperatingPoint(a, speed_rpm, p_im, p_ic, w_exh, fuel_per_rad, float(t_e))


class Bench:
    """A running bench: kernel state, fuel-delay buffer and seeded noise streams.

    Parameters
    ----------
    params, limits, sensors
        Frozen parameter sets.
    throttle_deg, speed_rpm
        Operating point the bench starts from, in steady state.
    mode
        Dyno mode at the start (``"speed"``, ``"torque"`` or ``"off"``).
    load_torque_nm
        Dyno torque command at the start in torque mode (absorbed, positive brakes).
    setpoint_ramp_rpm_per_s
        Rate limit of the dyno speed setpoint; 0 applies setpoint changes at once.
    seed
        Seed of the measurement-noise streams; the same seed gives bit-identical runs.
    """

    def __init__(
        self,
        params: BenchParams | None = None,
        *,
        limits: LimitParams | None = None,
        sensors: SensorParams | None = None,
        throttle_deg: float = 5.0,
        speed_rpm: float = 2000.0,
        mode: str = "speed",
        load_torque_nm: float = 0.0,
        setpoint_ramp_rpm_per_s: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.params = params or BenchParams()
        self.limits = limits or LimitParams()
        self.sensors = sensors or SensorParams()
        self.tables = build_tables(self.params, self.limits, self.sensors, setpoint_ramp_rpm_per_s)
        self.dt_s = CONTROL_PERIOD_S
        speed_stream, flange_stream = np.random.SeedSequence(seed).spawn(2)
        self._speed_rng = np.random.default_rng(speed_stream)
        self._flange_rng = np.random.default_rng(flange_stream)
        self.operating_point = engine_steady_state(self.params, self.tables, throttle_deg, speed_rpm)
        self.state, self.buffer = self._initial_state(self.operating_point, L.MODE_NAMES[mode], load_torque_nm)

    def _initial_state(self, op: OperatingPoint, mode: int, load_torque_nm: float) -> tuple[np.ndarray, np.ndarray]:
        c = self.tables.constants
        w = op.speed_rpm / RPM_PER_RAD_S
        s = np.zeros(L.N_STATES)
        s[L.S_THROTTLE_DEG] = op.throttle_deg
        s[L.S_P_IM_PA] = op.manifold_pressure_pa
        s[L.S_P_IC_PA] = op.boost_pressure_pa
        s[L.S_SPEED_RAD_S] = w
        if mode == L.MODE_SPEED:
            s[L.S_CURRENT_A] = (c[L.C_B] * w - op.engine_torque_nm) / c[L.C_KT]
        elif mode == L.MODE_TORQUE:
            s[L.S_CURRENT_A] = -load_torque_nm / c[L.C_KT]
        s[L.S_CURRENT_A] = min(max(s[L.S_CURRENT_A], -c[L.C_IMAX]), c[L.C_IMAX])
        s[L.S_INTEGRAL_RAD] = c[L.C_R] * s[L.S_CURRENT_A] / c[L.C_KI] if c[L.C_KI] > 0 else 0.0
        s[L.S_SETPOINT_RAD_S] = w
        s[L.S_EXHAUST_FLOW_KG_S] = op.exhaust_flow_kg_s
        s[L.S_FLANGE_NM] = op.engine_torque_nm
        s[L.S_PREV_MODE] = mode
        buf = np.full(L.DELAY_BUFFER_LEN, op.fuel_per_rad_kg)
        return s, buf

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, Any, Any]:
        """Everything :meth:`advance` changes (state, fuel buffer, noise streams), for :meth:`restore`."""
        return (self.state.copy(), self.buffer.copy(), self._speed_rng.bit_generator.state, self._flange_rng.bit_generator.state)

    def restore(self, snap: tuple[np.ndarray, np.ndarray, Any, Any]) -> None:
        """Return to a :meth:`snapshot`: advancing again reproduces the same samples bit for bit."""
        self.state[:], self.buffer[:] = snap[0], snap[1]
        self._speed_rng.bit_generator.state = snap[2]
        self._flange_rng.bit_generator.state = snap[3]

    @property
    def time_s(self) -> float:
        """Bench time of the next sample [s]."""
        return float(self.state[L.S_STEP] * self.dt_s)

    def advance(
        self,
        throttle_cmd_deg: np.ndarray,
        mode: np.ndarray,
        setpoint_rpm: np.ndarray,
        load_torque_nm: np.ndarray,
        out: np.ndarray | None = None,
        offset: int = 0,
    ) -> tuple[np.ndarray, int]:
        """Run ``len(throttle_cmd_deg)`` control periods.

        Parameters
        ----------
        throttle_cmd_deg, setpoint_rpm, load_torque_nm : ndarray, shape (n,)
            Inputs per period, float64.
        mode : ndarray of int64, shape (n,)
            Dyno mode per period (``layout.MODE_*``).
        out : ndarray, shape (N_CHANNELS, n_total), optional
            Channel-major array to write into from column ``offset``; allocated if absent.

        Returns
        -------
        block, code
            The written ``(N_CHANNELS, n_done)`` block (a view of ``out``) and the kernel's
            ``CODE_*`` status.
        """
        n = throttle_cmd_deg.shape[0]
        if out is None:
            out, offset = np.empty((L.N_CHANNELS, n)), 0
        speed_noise, flange_noise = self.draw_noise(n)
        n_done, code = self.step_arrays(
            np.ascontiguousarray(throttle_cmd_deg, dtype=np.float64),
            np.ascontiguousarray(mode, dtype=np.int64),
            np.ascontiguousarray(setpoint_rpm, dtype=np.float64),
            np.ascontiguousarray(load_torque_nm, dtype=np.float64),
            speed_noise,
            flange_noise,
            out,
            offset,
        )
        return out[:, offset : offset + n_done], code

    def draw_noise(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``n`` samples of encoder and flange noise (streams are chunk-invariant)."""
        speed_noise = np.zeros(n)
        if self.sensors.speed_noise_rpm > 0:
            speed_noise = self.sensors.speed_noise_rpm * np.asarray(self._speed_rng.standard_normal(n))
        flange_noise = np.zeros(n)
        if self.sensors.flange_noise_nm > 0:
            flange_noise = self.sensors.flange_noise_nm * np.asarray(self._flange_rng.standard_normal(n))
        return speed_noise, flange_noise

    def step_arrays(
        self,
        throttle_cmd_deg: np.ndarray,
        mode: np.ndarray,
        setpoint_rpm: np.ndarray,
        load_torque_nm: np.ndarray,
        speed_noise_rpm: np.ndarray,
        flange_noise_nm: np.ndarray,
        out: np.ndarray,
        offset: int,
    ) -> tuple[int, int]:
        """The raw kernel call on contiguous arrays (no checks, no allocation).

        The hot path of per-period external control.  Returns samples written and the ``CODE_*`` status.
        """
        t = self.tables
        n_done, code = run_kernel(
            self.state,
            self.buffer,
            t.constants,
            t.psi,
            t.c_ev,
            t.boost_pa,
            t.friction_base_pa,
            t.area_m2,
            t.turbo_decay,
            throttle_cmd_deg,
            mode,
            setpoint_rpm,
            load_torque_nm,
            speed_noise_rpm,
            flange_noise_nm,
            out,
            offset,
        )
        return int(n_done), int(code)
