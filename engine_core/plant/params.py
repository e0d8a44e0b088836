"""Frozen parameter sets of the bench: engine, dynamometer, shaft, dyno controller.

Defaults are the paper's Tables 2-4 (Özkan & Erbatur, Appl. Sci. 2026, 16, 4037) and the
calibrated mean-value engine of ``shared/design/plant.md``.  Every field carries its unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Speed grid [rpm] of the speed-dependent engine tables below.
C_EV_SPEED_RPM = (600.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 7000.0)
#: Volumetric-efficiency multiplier C_ev(N) on :data:`C_EV_SPEED_RPM` (assumed, plant.md §3).
C_EV = (0.86, 0.89, 0.92, 0.95, 0.96, 0.95, 0.92, 0.88)
#: Speed grid [rpm] of the boost target table.
BOOST_SPEED_RPM = (600.0, 1000.0, 1250.0, 1500.0, 1750.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 6500.0)
#: Maximum boost pressure, absolute [kPa]; calibrated to WOT 248 Nm and 112 kW (plant.md §3).
BOOST_MAX_KPA = (100.0, 112.0, 140.0, 172.0, 196.0, 200.0, 200.0, 195.0, 185.0, 172.0, 162.0)


@dataclass(frozen=True)
class EngineParams:
    """Mean-value 1.5 L turbocharged SI engine (plant.md §2-3).

    The throttle "degrees" are calibrated so that 3/5/10 deg at 2000 rpm give about
    23/50/95 Nm brake torque, the paper's operating points.
    """

    displacement_m3: float = 1.497e-3
    bore_m: float = 0.074
    stroke_m: float = 0.087
    compression_ratio: float = 10.0
    manifold_volume_m3: float = 1.5e-3
    manifold_temperature_k: float = 313.0
    ambient_pressure_pa: float = 101_325.0
    gas_constant_j_per_kgk: float = 287.0
    gamma: float = 1.4
    throttle_diameter_m: float = 0.051
    throttle_closed_angle_deg: float = 16.0
    throttle_discharge_coefficient: float = 0.80
    throttle_leak_area_m2: float = 7e-6
    pressure_ratio_linear: float = 0.98
    throttle_time_constant_s: float = 0.020
    c_ev_speed_rpm: tuple[float, ...] = C_EV_SPEED_RPM
    c_ev: tuple[float, ...] = C_EV
    residual_gas_exponent: float = 1.3
    stoich_air_fuel_ratio: float = 14.7
    lambda_: float = 1.0
    fuel_lower_heating_value_j_per_kg: float = 44e6
    combustion_efficiency: float = 0.68
    cylinder_gamma: float = 1.35
    aux_friction_factor: float = 1.0
    boundary_friction_pressure_bar: float = 1.3
    induction_to_power_deg: float = 360.0
    boost_speed_rpm: tuple[float, ...] = BOOST_SPEED_RPM
    boost_max_kpa: tuple[float, ...] = BOOST_MAX_KPA
    boost_demand_start_deg: float = 12.0
    boost_demand_full_deg: float = 35.0
    turbo_time_constant_s: float = 0.6
    turbo_reference_flow_kg_per_s: float = 0.050
    turbo_time_constant_min_s: float = 0.15
    turbo_time_constant_max_s: float = 2.5
    intake_loss_pa_per_kgps2: float = 5e5
    exhaust_backpressure_offset_pa: float = 3000.0
    exhaust_backpressure_pa_per_kgps: float = 4e5
    exhaust_boost_coupling: float = 1.1
    fuel_cut_speed_rpm: float = 6500.0
    fuel_resume_speed_rpm: float = 6300.0


@dataclass(frozen=True)
class DynoParams:
    """DC-motor dynamometer, LEM-200 D135 (paper Table 2, Eq. 2-3).

    ``armature_resistance_ohm`` is 16.95 mΩ.  Table 2 prints "16.95" without a unit; in
    ohms the current gain Kt/R would be 0.0124 Nm/V, the dyno would saturate at the bus
    voltage delivering about 2 Nm and the engine would run away (plant.md §4c).  In
    milliohms it is 12.4 Nm/V, so absorbing 76 Nm needs about -6 V of control voltage and
    -363 A, a normal low-voltage high-current traction motor.
    """

    torque_constant_nm_per_a: float = 0.21
    back_emf_constant_v_per_rad_s: float = 0.239
    armature_resistance_ohm: float = 16.95e-3
    armature_inductance_h: float = 16e-6
    bus_voltage_v: float = 96.0
    current_limit_a: float = 450.0


@dataclass(frozen=True)
class ShaftParams:
    """Rigid shaft of engine and dyno (paper Eq. 4, Table 3)."""

    inertia_kgm2: float = 0.155
    friction_nms_per_rad: float = 0.089


@dataclass(frozen=True)
class DynoControllerParams:
    """Dyno speed PI on the speed error in rad/s, output in volts (paper Table 4, Eq. 5-6).

    ``V = Ke * w_meas + P * e + I * integral(e)`` with ``e = w_ref - w_meas``.
    """

    proportional_v_per_rad_s: float = 1.05
    integral_v_per_rad: float = 0.95


@dataclass(frozen=True)
class BenchParams:
    """All plant parameters of one bench."""

    engine: EngineParams = field(default_factory=EngineParams)
    dyno: DynoParams = field(default_factory=DynoParams)
    shaft: ShaftParams = field(default_factory=ShaftParams)
    controller: DynoControllerParams = field(default_factory=DynoControllerParams)


@dataclass(frozen=True)
class LimitParams:
    """Staged overspeed limits on the measured speed: warning, then trip."""

    overspeed_warning_rpm: float = 5500.0
    overspeed_trip_rpm: float = 6000.0


@dataclass(frozen=True)
class SensorParams:
    """Measurement chain: encoder speed and an optional torque flange.

    The flange reads ``T_e - J_e dw/dt`` (``J_e`` the engine-side inertia, 0 = flange at
    the crank), first-order filtered at ``flange_cutoff_hz``, plus white noise.
    """

    speed_noise_rpm: float = 0.0
    speed_quantization_rpm: float = 0.0
    flange_noise_nm: float = 0.0
    flange_cutoff_hz: float = 200.0
    flange_engine_inertia_kgm2: float = 0.0
