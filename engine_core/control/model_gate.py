"""Quality gate: which identified models a controller may be designed on.

A controller tuned on a model is only as good as the model.  Before any PID or observer
is designed, each scheduling point's models must pass three checks:

* **fit floor** on the held-out record (the estimation record when none was held out):
  ``fit >= 100 (1 - 1/(1 + Ms_max))`` %.  A loop with ``Ms <= Ms_max`` has
  ``|T| <= 1 + Ms_max``, so it stays stable for relative model errors up to
  ``1/(1 + Ms_max)``; a normalised simulation error (``1 - fit/100``) larger than that
  says the model's error is of the size the robustness bound cannot absorb
  (60 % at the default ``Ms_max = 1.5``);
* **stable**: no pole outside the stability region;
* **off the boundary**: no pole whose time constant exceeds the identification record
  (an integrator-like pole the record cannot tell from ``s = 0``), i.e. ``Re s > -1/T_rec``
  or ``|z| > exp(-dt/T_rec)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine_core.control.disturbance_observer import _model_polys
from engine_core.errors import ModelQualityError
from engine_core.identification.base import IdentifiedModel

#: Length of the default identification record [s] (the paper's 20 s chirp, Eq. 18).
RECORD_LENGTH_S = 20.0
#: What to try when a model fails the gate.
FIX_HINT = (
    "identify this point again with another excitation amplitude, often a smaller one (identification run, "
    "excitation.amplitude_deg) "
    "or another model order (ss_order), and pass the passing models in model_ids; or leave the point out of "
    "schedule_throttle_deg"
)


def fit_floor_percent(ms_max: float) -> float:
    """The held-out fit floor [%] for a loop tuned to ``Ms <= ms_max`` (see the module docstring)."""
    return 100.0 * (1.0 - 1.0 / (1.0 + ms_max))


@dataclass(frozen=True)
class GateResult:
    """Outcome of the gate for one model: the fit used, the worst pole, failed checks."""

    fit_percent: float
    fit_record: str
    slowest_pole: complex
    pole_domain: str
    failures: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return not self.failures


def _poles(model: IdentifiedModel, slow_pair_rad_s: float | None) -> tuple[np.ndarray, float | None]:
    """Poles of the model (as the observer simplifies a continuous one) and its sample time (None if continuous)."""
    sys = model.to_control()  # type: ignore[attr-defined]
    if sys.dt not in (0, None):
        return np.asarray(sys.poles(), dtype=complex), float(sys.dt)
    if slow_pair_rad_s is not None:
        _, den, _ = _model_polys(np.asarray(sys.num[0][0], dtype=float), np.asarray(sys.den[0][0], dtype=float), slow_pair_rad_s)
        return np.roots(den).astype(complex), None
    return np.asarray(sys.poles(), dtype=complex), None


def check_model(
    model: IdentifiedModel,
    *,
    ms_max: float,
    record_length_s: float = RECORD_LENGTH_S,
    slow_pair_rad_s: float | None = None,
    check_boundary: bool = True,
) -> GateResult:
    """Run the three checks on one model (see the module docstring).

    For a continuous model meant for the observer, ``slow_pair_rad_s`` checks the poles of
    the simplified ``G_idsm`` the observer inverts (a cancelled slow pole-zero pair is not
    designed on); ``check_boundary=False`` skips the boundary check (for a TF whose
    simplification is not known yet).
    """
    rep = model.report
    held_out = rep.fit_percent_validation
    fit = float(held_out if held_out is not None else rep.fit_percent)
    record = "held-out" if held_out is not None else "estimation"
    floor = fit_floor_percent(ms_max)
    poles, dt = _poles(model, slow_pair_rad_s)
    failures: list[str] = []
    if not np.isfinite(fit) or fit < floor:
        failures.append(f"{record} fit {fit:.1f} % is below the {floor:.0f} % floor for Ms <= {ms_max:g}")
    if dt is None:
        worst = poles[np.argmax(poles.real)] if poles.size else complex(-np.inf)
        bound = -1.0 / record_length_s
        if worst.real >= 0.0:
            failures.append(f"unstable: pole at s = {worst:.4g} rad/s")
        elif check_boundary and worst.real > bound:
            failures.append(
                f"pole at s = {worst:.4g} rad/s on the stability boundary (slower than the {record_length_s:g} s record)"
            )
        domain = "s"
    else:
        worst = poles[np.argmax(np.abs(poles))] if poles.size else complex(0.0)
        bound = float(np.exp(-dt / record_length_s))
        if abs(worst) > 1.0:
            failures.append(f"unstable: pole at z = {worst:.5g} (|z| = {abs(worst):.5f} > 1)")
        elif check_boundary and abs(worst) > bound:
            failures.append(
                f"pole at z = {worst:.5g} on the stability boundary (|z| = {abs(worst):.5f} > {bound:.5f}, "
                f"slower than the {record_length_s:g} s record)"
            )
        domain = "z"
    return GateResult(fit, record, complex(worst), domain, tuple(failures))


def require_design_quality(
    model: IdentifiedModel,
    *,
    method: str,
    point_deg: float,
    speed_rpm: float,
    ms_max: float,
    field: str,
    source: str,
    slow_pair_rad_s: float | None = None,
    check_boundary: bool = True,
) -> GateResult:
    """Raise :class:`ModelQualityError` naming the point, model and failed check when ``model`` fails the gate."""
    res = check_model(model, ms_max=ms_max, slow_pair_rad_s=slow_pair_rad_s, check_boundary=check_boundary)
    if not res.passed:
        raise ModelQualityError(
            field,
            f"the {point_deg:g} deg scheduling point{f' at {speed_rpm:g} rpm' if np.isfinite(speed_rpm) else ''} cannot be "
            f"designed on: its {method.upper()} model "
            f"({source}) fails the quality gate: {'; '.join(res.failures)}. Fix: {FIX_HINT}",
        )
    return res
