"""The published figures of Özkan & Erbatur, Appl. Sci. 2026, 16, 4037, that results are compared with.

One copy for the whole product: the ``paper`` run embeds it in its summary and
``GET /api/meta`` serves it to the dashboard.
"""

from __future__ import annotations

from typing import Any

#: The paper's own figures (Özkan & Erbatur 2026: §4 fit %, Tables 5-9).
PAPER_FIGURES: dict[str, Any] = {
    "identification": {"ss": {"fit_percent": 91.57}, "narx": {"fit_percent": 98.42}, "hw": {"fit_percent": 94.65}},
    "validation": {
        "full_range": {"ss": {"rmse_nm": 0.0144}, "narx": {"rmse_nm": 0.5695}, "hw": {"rmse_nm": 0.0389}},
        "60_74_nm": {"ss": {"rmse_nm": 0.5241}, "hw": {"rmse_nm": 0.4313}},
        "63_64_nm": {"ss": {"rmse_nm": 0.0126}, "hw": {"rmse_nm": 0.0405}},
    },
    # Which table each validation sequence's figures are from, and whether the paper's test is ours:
    # Tables 6 and 7 are the steps we run (60 -> 74 Nm, 63 -> 64 Nm, SS and HW only); Table 5 is the
    # paper's own full-range sequence, which it does not publish, so ours is a different test.
    "validation_tables": {
        "full_range": {"table": "Table 5", "same_test": False},
        "60_74_nm": {"table": "Table 6", "same_test": True},
        "63_64_nm": {"table": "Table 7", "same_test": True},
    },
    "cruise": {
        "ramp_up": {
            "gain_scheduled": {"max_deviation_rpm": 50.0, "rmse_rpm": 26.29},
            "gain_scheduled_dob": {"max_deviation_rpm": 28.0, "rmse_rpm": 9.36},
        },
        "ramp_down": {
            "gain_scheduled": {"max_deviation_rpm": 62.0, "rmse_rpm": 27.72},
            "gain_scheduled_dob": {"max_deviation_rpm": 37.0, "rmse_rpm": 12.7},
        },
    },
}

#: The speed of the paper's experiments [rpm] (§3-7).
PAPER_SPEED_RPM = 2000.0
#: The paper's shaft friction (Table 3) [Nm s/rad]: the only speed damping of its model.
PAPER_SHAFT_FRICTION_NMS_PER_RAD = 0.089


def ratio(ours: float | None, paper: float | None) -> float | None:
    """``ours / paper`` (None when either is missing or the paper's is zero)."""
    if ours is None or paper is None or paper == 0.0:
        return None
    return float(ours) / float(paper)


def comparison_notes(
    effective_damping_nms_per_rad: list[float] | None, speed_rpm: float, *, validation_pre_roll_s: float | None = None
) -> dict[str, str]:
    """One sentence for each of the largest gaps between our figures and the paper's.

    ``effective_damping_nms_per_rad`` is measured from the simulator at each scheduling point
    (:func:`engine_core.control.cruise.effective_damping_nms_per_rad`); without it (a
    validation run) the cruise sentence is left out.  ``validation_pre_roll_s`` (the
    validation loops' settling time left out of their RMSE, s) adds the sentence on what the
    validation RMSE covers (a run with closed-loop validation).
    """
    notes: dict[str, str] = {}
    if effective_damping_nms_per_rad:
        lo, hi = min(effective_damping_nms_per_rad), max(effective_damping_nms_per_rad)
        damping = f"{lo:.2f}" if round(lo, 2) == round(hi, 2) else f"{lo:.2f}-{hi:.2f}"
        notes["cruise"] = (
            f"Our engine damps speed changes far more than the paper's shaft friction alone (effective damping "
            f"{damping} against {PAPER_SHAFT_FRICTION_NMS_PER_RAD} Nm·s/rad, measured from the simulator), "
            "so our deviations are several times smaller."
        )
    notes |= {
        "validation": "Table 5 is the paper's RMSE on its own full-range sequence, which it does not publish; our full-range "
        "sequence (30 -> 90 -> 30 Nm in 20 Nm steps of 3 s) is a different test, so Table 5 is shown beside it for reference, "
        "with no ratio. Tables 6 and 7 are the steps we run (60 -> 74 Nm and 63 -> 64 Nm) and report SS and HW only.",
        "rmse": "RMSE depends on run length: ours is over the whole run (Eq. 27; 30 s for the paper's ramps), the paper's over its own, unpublished window.",
    }
    if validation_pre_roll_s is not None:
        notes["validation_rmse"] = (
            "Our validation RMSE is Eq. 21 (the engine's loop against each model's loop) over each sequence after the "
            f"{validation_pre_roll_s:g} s pre-roll, sampled at the models' rate; the paper does not state its window."
        )
    if abs(speed_rpm - PAPER_SPEED_RPM) > 1e-6:
        notes["operating_point"] = f"This run is at {speed_rpm:g} rpm; the paper's figures are at {PAPER_SPEED_RPM:g} rpm."
    return notes
