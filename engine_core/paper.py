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
    "cruise": {
        "ramp_up": {"gain_scheduled": {"max_deviation_rpm": 50.0, "rmse_rpm": 26.29},
                    "gain_scheduled_dob": {"max_deviation_rpm": 28.0, "rmse_rpm": 9.36}},
        "ramp_down": {"gain_scheduled": {"max_deviation_rpm": 62.0, "rmse_rpm": 27.72},
                      "gain_scheduled_dob": {"max_deviation_rpm": 37.0, "rmse_rpm": 12.7}},
    },
}
