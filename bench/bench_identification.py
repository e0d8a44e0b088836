"""Benchmark of the identification estimators on an engine-like 60 s, 1 kHz chirp record.

Truth: throttle_deg -> torque_nm, gain 13 Nm/deg, poles tau = 62 ms and 20 ms, 30 ms input
delay, a mild static nonlinearity (cubic softening), chirp 0.1-10 Hz +/-1 deg (paper
Eq. 18), output noise 1 % of the output std. Peers: nfoursid (N4SID) and sysidentpy
(polynomial NARX), guarded imports. Run: ``python bench/bench_identification.py``.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.signal

from engine_core.identification import fit_percent, identify
from engine_core.identification._data import decimate

DT_S = 1e-3
DURATION_S = 60.0


def engine_like_record(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return (throttle_deg, torque_nm) deviations, 60 000 samples at 1 kHz."""
    rng = np.random.default_rng(seed)
    n = int(DURATION_S / DT_S)
    t = np.arange(n) * DT_S
    w1, w2 = 2 * np.pi * 0.1, 2 * np.pi * 10.0
    u = np.cos(w1 * t + (w2 - w1) * t**2 / (2 * DURATION_S))
    s = u - 0.08 * u**3  # mild static nonlinearity
    delay = round(0.030 / DT_S)
    s_delayed = np.concatenate([np.full(delay, s[0]), s[:-delay]])
    sys_c = scipy.signal.lti([13.0], np.polymul([0.062, 1.0], [0.020, 1.0]))
    y = sys_c.output(s_delayed, t)[1]
    return u, y + 0.01 * np.std(y) * rng.standard_normal(n)


def _timed(label: str, fn) -> None:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    try:
        fit = fn()
    except ImportError:
        print(f"{label:34s} not installed")
        return
    print(f"{label:34s} {time.perf_counter() - t0:7.3f} s   fit {fit:7.2f} %")


def main() -> None:
    u, y = engine_like_record()
    u_d, y_d = decimate(u, 5), decimate(y, 5)  # the same 200 Hz record our estimators use
    print(f"record: {u.size} samples at {1 / DT_S:.0f} Hz; fit % = free-run on the 200 Hz record")
    for method, opts in (("ss", {}), ("ss", {"refine": False}), ("narx", {}), ("hw", {}), ("tf", {})):
        label = f"engine_core {method} {opts or ''}"
        _timed(label, lambda m=method, o=opts: identify(m, u=u, y=y, dt_s=DT_S, **o).report.fit_percent)

    def nfoursid_fit() -> float:
        import pandas as pd
        from nfoursid.nfoursid import NFourSID

        df = pd.DataFrame({"u": u_d, "y": y_d})
        model = NFourSID(df, output_columns=["y"], input_columns=["u"], num_block_rows=10)
        model.subspace_identification()
        ss, _ = model.system_identification(rank=2)
        x = np.zeros(2)
        y_hat = np.empty(u_d.size)
        a, b, c, d = ss.a, ss.b, ss.c, ss.d
        for k in range(u_d.size):
            y_hat[k] = float((c @ x)[0] + d[0, 0] * u_d[k])
            x = a @ x + b[:, 0] * u_d[k]
        return fit_percent(y_d, y_hat)

    def sysidentpy_fit() -> float:
        from sysidentpy.basis_function import Polynomial
        from sysidentpy.model_structure_selection import FROLS

        model = FROLS(order_selection=False, n_terms=8, ylag=2, xlag=8,
                      basis_function=Polynomial(degree=2))
        model.fit(X=u_d.reshape(-1, 1), y=y_d.reshape(-1, 1))
        y_hat = model.predict(X=u_d.reshape(-1, 1), y=y_d[:8].reshape(-1, 1), steps_ahead=None)
        return fit_percent(y_d[8:], y_hat[8:, 0])

    _timed("nfoursid N4SID (order 2)", nfoursid_fit)
    _timed("sysidentpy FROLS polynomial NARX", sysidentpy_fit)


if __name__ == "__main__":
    main()
