"""loop_margins: python-control's FRD margins, evaluated on whole arrays.

Oracles: the closed form of ``L = K / (s (s + 1) (s + 2))`` (phase crossover at sqrt(2) rad/s,
gain margin 6 / K, gain crossover and phase margin from |L| = 1; tolerance 1e-6 relative on a 4000-point grid) and python-control's
``stability_margins`` on the same data (the same spline and roots: equal to 1e-12).
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.optimize

from engine_core.control.loop import loop_margins

OMEGA = np.geomspace(1e-2, 1e2, 4000)


def _loop(k: float, delay_s: float = 0.0) -> np.ndarray:
    s = 1j * OMEGA
    return k / (s * (s + 1.0) * (s + 2.0)) * np.exp(-s * delay_s)


@pytest.mark.parametrize("k", [0.5, 1.0, 3.0])
def test_gain_margin_of_the_third_order_integrator_loop(k: float) -> None:
    gm, pm, wc = loop_margins(_loop(k), OMEGA)
    assert gm == pytest.approx(6.0 / k, rel=1e-6)
    # Gain crossover from |L| = k / (w sqrt(w^2 + 1) sqrt(w^2 + 4)) = 1; phase -90 - atan(w) - atan(w / 2) deg.
    wc_exact = scipy.optimize.brentq(lambda w: k / (w * np.hypot(w, 1.0) * np.hypot(w, 2.0)) - 1.0, 1e-3, 1e2)
    assert wc == pytest.approx(wc_exact, rel=1e-6)
    assert pm == pytest.approx(90.0 - np.degrees(np.arctan(wc_exact) + np.arctan(wc_exact / 2.0)), abs=1e-5)


@pytest.mark.parametrize(("k", "delay_s"), [(0.5, 0.0), (1.0, 0.3), (8.0, 0.0), (1e-4, 0.0)])
def test_equals_python_controls_stability_margins(k: float, delay_s: float) -> None:
    loop = _loop(k, delay_s)
    gm, pm, _, _, wc, _ = ct.stability_margins(ct.frd(loop, OMEGA))
    mine = loop_margins(loop, OMEGA)
    np.testing.assert_allclose(mine, (gm, pm, wc), rtol=1e-12)  # k = 1e-4: no gain crossover, pm inf and wc nan on both
