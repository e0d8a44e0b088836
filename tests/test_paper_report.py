"""engine_core.paper_report and engine_core.paper on a constructed summary: what the text says and the notes.

Oracles: the constructed figures themselves (a ratio only where the paper's test is ours; a throttle
rate printed to 3 significant digits, checked against the digits of the value written in).
"""

from __future__ import annotations

import pytest

from engine_core import PAPER_FIGURES, paper_table_text
from engine_core.paper import comparison_notes
from engine_core.paper_report import significant


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.91412, "0.914"),
        (12.345, "12.3"),
        (199.9999, "200"),
        (200.0, "200"),
        (1234.6, "1235"),
        (0.000123456, "0.000123"),
        (0.0, "0"),
    ],
)
def test_significant_digits_in_fixed_notation(value: float, text: str) -> None:
    assert significant(value) == text


def _metrics(rate: float) -> dict:
    return {"max_deviation_rpm": 17.4, "rmse_rpm": 8.0, "ms": 1.5, "ms_between_points": 2.7, "max_throttle_rate_deg_per_s": rate}


def _summary() -> dict:
    loop = {"rmse_nm": 0.5, "diverged": False, "oscillating": False}
    return {
        "paper": PAPER_FIGURES,
        "operating_point": {"speed_rpm": 2000.0, "identification_throttle_deg": 5.0, "paper_speed_rpm": 2000.0},
        "identification": {m: {"fit_percent": 97.0} for m in ("ss", "narx", "hw")},
        "validation_pi": {"kp_deg_per_nm": 0.03, "ki_deg_per_nm_s": 0.5, "source": "tuned", "ms": 1.5},
        "validation": {"full_range": {"ss": loop}, "60_74_nm": {"ss": loop}},
        "cruise": {"ramp_up": {"gain_scheduled": _metrics(0.91412), "gain_scheduled_dob": _metrics(199.9999)}},
        "design": {"flagged": []},
        "comparison_notes": {},
        "elapsed_s": 1.0,
        "timings_s": {"identification": 1.0},
    }


def test_paper_text_gives_a_ratio_only_for_the_papers_own_test_and_the_rate_to_3_digits() -> None:
    lines = paper_table_text(_summary()).splitlines()
    full = next(x for x in lines if x.strip().startswith("full_range ss"))
    same = next(x for x in lines if x.strip().startswith("60_74_nm ss"))
    assert full.rstrip().endswith("n/c") and "x" not in full.split()[-1]  # Table 5: the paper's own sequence
    assert same.rstrip().endswith(f"{0.5 / 0.5241:6.2f}x")  # Table 6: the same steps, ours / paper
    assert any("n/c: not comparable" in x for x in lines)
    gs = next(x for x in lines if "ramp_up GS PID " in x and "DOB" not in x)
    dob = next(x for x in lines if "ramp_up GS PID + DOB" in x)
    assert gs.split()[-1] == "0.914" and dob.split()[-1] == "200"


def test_validation_notes_agree_with_the_tables_and_say_what_the_rmse_covers() -> None:
    notes = comparison_notes(None, 2000.0, validation_pre_roll_s=3.0)
    tables = PAPER_FIGURES["validation_tables"]
    assert set(tables) == set(PAPER_FIGURES["validation"])
    assert not tables["full_range"]["same_test"] and tables["60_74_nm"]["same_test"] and tables["63_64_nm"]["same_test"]
    assert "Table 5" in notes["validation"] and "no ratio" in notes["validation"]
    assert "after the 3 s pre-roll" in notes["validation_rmse"] and "Eq. 21" in notes["validation_rmse"]
    # Tables 6 and 7 report SS and HW only, as the note says
    assert set(PAPER_FIGURES["validation"]["60_74_nm"]) == set(PAPER_FIGURES["validation"]["63_64_nm"]) == {"ss", "hw"}
    assert "validation_rmse" not in comparison_notes(None, 2000.0)  # a cruise run has no validation loops
