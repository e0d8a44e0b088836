"""The ``paper`` run's summary as plain text: the paper's tables beside ours, with ratios."""

from __future__ import annotations

import math
from typing import Any

from engine_core.control.cruise import CONTROLLER_LABELS
from engine_core.paper import ratio


def _r(x: float | None) -> str:
    return f"{x:6.2f}x" if x is not None else "      —"


def significant(value: float, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits in fixed notation (0.457, 12.3, 200, 1234).

    A peak throttle rate spans 0.1 to 10 000 deg/s: a fixed number of decimals would show
    "0" for a slow ramp, and ``:.3g`` would show 1234 as "1.23e+03".  Exponent form is kept
    for magnitudes below 1e-4, where fixed notation would need more than six decimals.
    """
    if value == 0.0 or not math.isfinite(value):
        return f"{value:g}"
    decimals = digits - 1 - math.floor(math.log10(abs(value)))
    if decimals > 6:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{max(decimals, 0)}f}"


def _ms(ms: float | None, unstable: int, width: int) -> str:
    """An Ms column: the number, "unstable" when a checked loop is (Ms unbounded), "—" when not checked."""
    if ms is not None:
        return f"{ms:{width}.2f}"
    return f"{'unstable' if unstable else '—':>{width}s}"


def paper_table_text(summary: dict[str, Any]) -> str:
    """The paper's tables side by side with ours (ratio = ours / paper), plus the robustness table."""
    p = summary["paper"]
    op = summary.get("operating_point", {})
    lines = [
        f"Operating point: {op.get('speed_rpm', 2000):g} rpm; identification and validation at "
        f"{op.get('identification_throttle_deg', 5):g} deg; paper at {op.get('paper_speed_rpm', 2000):g} rpm"
    ]
    lines.append(f"{'Identification fit % (held-out chirp)':<44s}{'ours':>8s}{'paper':>8s}{'ratio':>9s}")
    for m in ("ss", "narx", "hw"):
        ours, ref = summary["identification"][m]["fit_percent"], p["identification"][m]["fit_percent"]
        lines.append(f"  {m:<42s}{ours:8.2f}{ref:8.2f}{_r(ratio(ours, ref)):>9s}")
    pi = summary.get("validation_pi", {})
    ms = f", Ms {pi['ms']:.2f}" if pi.get("ms") is not None else ""
    lines.append(
        f"{'Closed-loop validation RMSE [Nm]':<44s}{'ours':>8s}{'paper':>8s}{'ratio':>9s}"
        f"   torque PI kp {pi.get('kp_deg_per_nm', float('nan')):.4f} ki {pi.get('ki_deg_per_nm_s', float('nan')):.3f} ({pi.get('source', '?')}{ms})"
    )
    tables = p.get("validation_tables", {})
    for seq, per in summary["validation"].items():
        same_test = tables.get(seq, {}).get("same_test", True)
        for m, e in per.items():
            ref = p["validation"].get(seq, {}).get(m, {}).get("rmse_nm")
            # a ratio only where the paper's test is ours (Table 5's full-range sequence is the paper's own)
            rat = _r(ratio(e["rmse_nm"], ref)) if same_test else "  n/c"
            lines.append(
                f"  {seq + ' ' + m:<42s}{e['rmse_nm']:8.4f}{ref if ref is not None else '—':>8}{rat:>9s}"
                + ("  (oscillating)" if e["oscillating"] else "")
            )
    if any(not t.get("same_test", True) for t in tables.values()):
        lines.append("  n/c: not comparable, the paper's full-range sequence (Table 5) is its own, unpublished")
    lines.append(
        f"{'Cruise: max deviation / RMSE [rpm]':<44s}{'Ms':>6s}{'(between)':>10s}{'ours':>17s}{'paper':>14s}{'ratio':>17s}"
        f"{'peak throttle rate [deg/s]':>28s}"
    )
    for ramp, per in summary["cruise"].items():
        for c, e in per.items():
            ref = p["cruise"][ramp].get(c)
            ref_s = f"{ref['max_deviation_rpm']:.0f} / {ref['rmse_rpm']:.2f}" if ref else "—"
            rat = (
                f"{_r(ratio(e['max_deviation_rpm'], ref['max_deviation_rpm']))} / {_r(ratio(e['rmse_rpm'], ref['rmse_rpm']))}"
                if ref
                else "—"
            )
            ms_s = _ms(e.get("ms"), e.get("unstable_loops", 0), 6) + _ms(
                e.get("ms_between_points"), e.get("unstable_loops_between_points", 0), 10
            )
            lines.append(
                f"  {ramp + ' ' + CONTROLLER_LABELS.get(c, c):<42s}{ms_s}{e['max_deviation_rpm']:9.2f} / {e['rmse_rpm']:5.2f}"
                f"{ref_s:>14s}{rat:>17s}{significant(e['max_throttle_rate_deg_per_s']):>28s}"
            )
    flagged = summary.get("design", {}).get("flagged", [])
    if flagged:
        lines.append(
            f"Combined-loop checks above the bound (Ms > {summary['design'].get('combined_ms_max')} for the DOB, "
            f"> {summary['design'].get('ms_max')} for the PIDs) or unstable:"
        )
        lines.extend(f"  {f}" for f in flagged)
    rob = summary.get("robustness")
    if rob:
        kinds = rob["controllers"]
        lines.append(f"Robustness ({rob['duration_s']:g} s runs): max deviation / RMSE [rpm]")
        width = max(44, *(len(sc["description"]) + 1 for sc in rob["scenarios"].values()))
        lines.append(f"  {'scenario':<{width}s}" + "".join(f"{CONTROLLER_LABELS.get(k, k):>22s}" for k in kinds))
        for sc in rob["scenarios"].values():
            cells = "".join(
                f"{c['max_deviation_rpm']:12.2f} / {c['rmse_rpm']:6.2f}" + ("" if c["status"] == "succeeded" else "!")
                for c in (sc["controllers"][k] for k in kinds)
            )
            lines.append(f"  {sc['description']:<{width}s}{cells}")
        lines.extend(f"Note: {note}" for note in rob.get("notes", []))
    for note in summary.get("comparison_notes", {}).values():
        lines.append(f"Note: {note}")
    lines.append(
        "elapsed: "
        + f"{summary['elapsed_s']:.2f} s ("
        + ", ".join(f"{k} {v:.2f} s" for k, v in summary["timings_s"].items())
        + ")"
    )
    if "cpu_s" in summary:
        lines.append(
            f"CPU time: {summary['cpu_total_s']:.2f} s (" + ", ".join(f"{k} {v:.2f} s" for k, v in summary["cpu_s"].items()) + ")"
        )
    return "\n".join(lines)
