"""Mean-value engine relations (plant.md §2), as scalar functions.

The functions are plain float arithmetic compiled with numba; the fast kernel
(:mod:`engine_core.plant.kernel`) inlines them, and the steady-state solver
(:mod:`engine_core.plant.bench`), the continuous-time model
(:mod:`engine_core.plant.continuous`) and the slow reference integration
(:mod:`engine_core.plant.reference`) call the same code, so all of them use one definition
of each relation.  The air-path relations take the kernel's constants vector ``c``
(indices in :mod:`engine_core.plant.layout`).  Pressures are in Pa, flows in kg/s, angles in degrees, speeds in rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine_core.plant import layout as L
from engine_core.plant.params import EngineParams


def critical_pressure_ratio(gamma: float) -> float:
    """Pressure ratio below which the throttle orifice is choked, ``(2/(g+1))^(g/(g-1))``."""
    return float((2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0)))


def psi_exact(pressure_ratio: float, gamma: float, pressure_ratio_linear: float) -> float:
    """Compressible-flow function Psi(Pi) of the throttle orifice.

    Notes
    -----
    ``Psi = sqrt(2g/(g-1) (Pi^(2/g) - Pi^((g+1)/g)))`` between the critical ratio and
    ``pressure_ratio_linear``; constant (choked) below the critical ratio; linear to 0 at
    Pi = 1 above ``pressure_ratio_linear``, which keeps the manifold equation non-stiff
    (MVEMLib, LiU TCSI model).
    """

    def subsonic(pr: float) -> float:
        k = 2.0 * gamma / (gamma - 1.0)
        return math.sqrt(max(k * (pr ** (2.0 / gamma) - pr ** ((gamma + 1.0) / gamma)), 0.0))

    pcr = critical_pressure_ratio(gamma)
    pr = min(max(pressure_ratio, 0.0), 1.0)
    if pr <= pcr:
        return subsonic(pcr)
    if pr <= pressure_ratio_linear:
        return subsonic(pr)
    return subsonic(pressure_ratio_linear) * (1.0 - pr) / (1.0 - pressure_ratio_linear)


def psi_table(params: EngineParams, n_intervals: int = 4000) -> np.ndarray:
    """Psi(Pi) on a uniform grid of Pi in [0, 1] for linear interpolation in the kernel.

    With 4000 intervals a node falls on any ``pressure_ratio_linear`` given to 0.00025,
    such as 0.98.  That is Psi's only kink (the choked branch joins the subsonic one with
    zero slope), so the interpolation error stays below 1e-6.
    """
    grid = np.linspace(0.0, 1.0, n_intervals + 1)
    return np.array([psi_exact(float(p), params.gamma, params.pressure_ratio_linear) for p in grid])


@njit(cache=True, error_model="numpy")
def throttle_area_m2(angle_deg: float, diameter_m: float, closed_angle_deg: float, cd: float, leak_m2: float) -> float:
    """Effective throttle area of a butterfly plate (Heywood), ``A_leak + Cd pi/4 D^2 (1 - cos(a+phi0)/cos(phi0))``."""
    phi0 = closed_angle_deg * (math.pi / 180.0)
    a = min(max(angle_deg, 0.0), 90.0 - closed_angle_deg) * (math.pi / 180.0)
    return leak_m2 + cd * 0.25 * math.pi * diameter_m * diameter_m * (1.0 - math.cos(a + phi0) / math.cos(phi0))


@njit(cache=True, error_model="numpy")
def table_lookup(table: np.ndarray, x: float, x0: float, dx: float) -> float:
    """Linear interpolation on a uniform grid ``x0 + k dx``, clamped at both ends."""
    u = (x - x0) / dx
    n = table.shape[0]
    if u <= 0.0:
        return table[0]
    if u >= n - 1:
        return table[n - 1]
    j = int(u)
    f = u - j
    return table[j] + f * (table[j + 1] - table[j])


@njit(cache=True, error_model="numpy")
def smoothstep(x: float) -> float:
    """C1 smoothstep on [0, 1]: 0 below, 1 above, ``3x^2 - 2x^3`` between."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True, error_model="numpy")
def psi_lookup(psi_tab: np.ndarray, pressure_ratio: float) -> tuple[float, float]:
    """Psi and dPsi/dPi from the uniform table on [0, 1] (value and local slope)."""
    n = psi_tab.shape[0]
    step = 1.0 / (n - 1)
    u = min(max(pressure_ratio, 0.0), 1.0) / step
    j = min(int(u), n - 2)
    f = u - j
    slope = (psi_tab[j + 1] - psi_tab[j]) / step
    return psi_tab[j] + f * (psi_tab[j + 1] - psi_tab[j]), slope


@njit(cache=True, error_model="numpy")
def throttle_flow(area_m2: float, p_up_pa: float, p_down_pa: float, sqrt_rt: float, psi_tab: np.ndarray) -> tuple[float, float]:
    """Throttle mass flow [kg/s] and its derivative with respect to the downstream pressure.

    Notes
    -----
    ``W = A_eff p_up / sqrt(R T) Psi(p_down / p_up)``, sign-reversed with the roles of the
    pressures swapped when ``p_down > p_up`` (back flow).
    """
    if p_down_pa <= p_up_pa:
        psi, dpsi = psi_lookup(psi_tab, p_down_pa / p_up_pa)
        return area_m2 * p_up_pa / sqrt_rt * psi, area_m2 / sqrt_rt * dpsi
    ratio = p_up_pa / p_down_pa
    psi, dpsi = psi_lookup(psi_tab, ratio)
    return -area_m2 * p_down_pa / sqrt_rt * psi, -area_m2 / sqrt_rt * (psi - ratio * dpsi)


@njit(cache=True, error_model="numpy")
def cylinder_flow(
    p_im_pa: float, p_em_pa: float, k_cyl: float, compression_ratio: float, resid_exp: float
) -> tuple[float, float]:
    """Speed-density cylinder air flow [kg/s] and its derivative with respect to ``p_im``.

    Notes
    -----
    ``W_cyl = eta_v p_im Vd N / (120 R T_im)`` with the residual-gas volumetric efficiency
    ``eta_v = C_ev(N) (rc - (p_em/p_im)^(1/1.3)) / (rc - 1)`` (LiU TCSI).  ``k_cyl``
    collects ``C_ev(N) Vd N / (120 R T_im (rc - 1))``.
    """
    if p_im_pa <= 0.0:
        return 0.0, k_cyl * compression_ratio
    x = (p_em_pa / p_im_pa) ** resid_exp
    flow = k_cyl * p_im_pa * (compression_ratio - x)
    if flow <= 0.0:
        return 0.0, 0.0
    return flow, k_cyl * (compression_ratio - (1.0 - resid_exp) * x)


@njit(cache=True, error_model="numpy")
def brake_torque(
    fuel_per_rad_kg: float,
    p_im_pa: float,
    p_em_pa: float,
    speed_rad_s: float,
    friction_base_pa: float,
    q_lhv_eta: float,
    torque_per_pa: float,
    friction_bmep_coef: float,
) -> tuple[float, float, float, float]:
    """Brake torque = indicated - pumping - friction [Nm], and the three parts.

    Notes
    -----
    ``T_ig = eta_ig q_lhv m_f/rad``; ``T_pump = Vd/(4 pi) (p_em - p_im)``;
    ``FMEP = F0(N) + c BMEP`` with ``BMEP = IMEP_g - PMEP - FMEP``, solved in closed form.
    The loss torques fade to zero below 10 rad/s so a stopped engine makes no torque.
    """
    fade = min(max(speed_rad_s / 10.0, 0.0), 1.0)
    t_ind = q_lhv_eta * fuel_per_rad_kg
    t_pump = torque_per_pa * (p_em_pa - p_im_pa) * fade
    imep_net_pa = (t_ind - t_pump) / torque_per_pa
    bmep_pa = (imep_net_pa - friction_base_pa * fade) / (1.0 + friction_bmep_coef * fade)
    t_fric = torque_per_pa * (friction_base_pa + friction_bmep_coef * bmep_pa) * fade
    return t_ind - t_pump - t_fric, t_ind, t_pump, t_fric


# --- air-path relations on the constants vector -------------------------------------------------
@njit(cache=True, error_model="numpy")
def exhaust_pressure_pa(exhaust_flow_kg_s: float, p_ic_pa: float, c: np.ndarray) -> float:
    """Exhaust manifold pressure: ambient + offset + a term in exhaust flow + a share of the boost."""
    return (
        c[L.C_P_AMB]
        + c[L.C_PEM_OFFSET]
        + c[L.C_PEM_PER_FLOW] * exhaust_flow_kg_s
        + c[L.C_PEM_BOOST] * max(p_ic_pa - c[L.C_P_AMB], 0.0)
    )


@njit(cache=True, error_model="numpy")
def boost_target_pa(throttle_cmd_deg: float, boost_max_pa: float, throttle_flow_kg_s: float, c: np.ndarray) -> float:
    """Steady intercooler pressure the turbo drives towards: boost demand by throttle, less the intake loss."""
    demand = smoothstep((throttle_cmd_deg - c[L.C_BOOST_A0]) / (c[L.C_BOOST_A1] - c[L.C_BOOST_A0]))
    return c[L.C_P_AMB] + demand * (boost_max_pa - c[L.C_P_AMB]) - c[L.C_K_LOSS] * throttle_flow_kg_s * throttle_flow_kg_s


@njit(cache=True, error_model="numpy")
def turbo_time_constant_s(exhaust_flow_kg_s: float, c: np.ndarray) -> float:
    """Turbo lag ``tau0 (W0 / W_exh)^0.7``, clamped to [tau_min, tau_max] (slower at low exhaust flow)."""
    tau = c[L.C_TAU_TC0] * (c[L.C_W_TC0] / max(exhaust_flow_kg_s, 1e-6)) ** 0.7
    return min(max(tau, c[L.C_TAU_TC_MIN]), c[L.C_TAU_TC_MAX])


@njit(cache=True, error_model="numpy")
def cylinder_flow_gain(c_ev: float, speed_rad_s: float, c: np.ndarray) -> float:
    """``k_cyl = C_ev(N) Vd w / (4 pi R T_im (rc - 1))`` of :func:`cylinder_flow` (no flow backwards)."""
    return c_ev * c[L.C_VD_M3] / (4.0 * math.pi * c[L.C_RT_IM] * (c[L.C_RC] - 1.0)) * max(speed_rad_s, 0.0)


@njit(cache=True, error_model="numpy")
def induction_delay_s(speed_rpm: float, c: np.ndarray) -> float:
    """Induction-to-power delay ``theta / (6 N)`` [s] (theta in crank degrees), capped at the buffer's reach."""
    return min(c[L.C_IND_DEG] / (6.0 * max(speed_rpm, 1.0)), c[L.C_MAX_DELAY_S])


@njit(cache=True, error_model="numpy")
def fuel_per_rad_kg(cylinder_flow_kg_s: float, speed_rad_s: float, c: np.ndarray) -> float:
    """Fuel per radian at the air-fuel ratio; none below 1 rad/s (a stopped engine is not fuelled)."""
    if speed_rad_s > 1.0:
        return cylinder_flow_kg_s / (c[L.C_AFS_LAMBDA] * speed_rad_s)
    return 0.0
