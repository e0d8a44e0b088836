"""Model export: the .mat variables and the python-control snippet simulate to the model's own output."""

from __future__ import annotations

import io

import control
import numpy as np
import pytest
import scipy.io
import scipy.signal

from engine_core.datasets.export import mat_bytes
from engine_core.errors import ConfigError
from engine_core.identification import identify
from engine_core.identification.export import mat_variables, python_snippet

DT = 0.01
RNG = np.random.default_rng(21)
U = np.repeat(RNG.uniform(-1, 1, 250), 8)
Y = scipy.signal.lfilter([0, 0, 0.01, 0.015, 0.005], np.poly([0.9, 0.7]), U) + 0.002 * RNG.standard_normal(U.size)
U_TEST = np.repeat(np.random.default_rng(22).uniform(-1, 1, 60), 8)


def _loaded(model: object) -> dict[str, np.ndarray]:
    return scipy.io.loadmat(io.BytesIO(mat_bytes(mat_variables(model))))  # type: ignore[arg-type]


def _shift(x: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([np.zeros(k), x[: x.size - k]])


def test_ss_mat_simulates_like_the_model() -> None:
    model = identify("ss", u=U, y=Y, dt_s=DT, order=2, nk=2).with_offsets(5.0, 50.0)
    m = _loaded(model)
    assert float(m["Ts"][0, 0]) == DT and int(m["InputDelay"][0, 0]) == 2
    assert float(m["u_offset"][0, 0]) == 5.0 and float(m["y_offset"][0, 0]) == 50.0
    y = scipy.signal.dlsim((m["A"], m["B"], m["C"], m["D"], DT), _shift(U_TEST, int(m["InputDelay"][0, 0])))[1]
    np.testing.assert_allclose(y[:, 0], model.simulate(U_TEST), rtol=0, atol=1e-9)  # round-off only
    ns: dict[str, object] = {}
    exec(python_snippet(model), ns)
    sys = ns["sys"]
    y_ctl = control.forced_response(sys, U=U_TEST).outputs  # type: ignore[call-overload]
    np.testing.assert_allclose(np.ravel(y_ctl), model.simulate(U_TEST), rtol=0, atol=1e-9)


def test_tf_mat_simulates_like_the_model() -> None:
    model = identify("tf", u=U, y=Y, dt_s=DT, nk=2)
    m = _loaded(model)
    assert float(m["Ts"][0, 0]) == 0.0 and float(m["InputDelay_s"][0, 0]) == pytest.approx(2 * DT)
    bd, ad, _ = scipy.signal.cont2discrete((m["num"][0], m["den"][0]), float(m["Ts_model"][0, 0]), method="zoh")
    y = scipy.signal.lfilter(np.ravel(bd), ad, _shift(U_TEST, int(m["InputDelay"][0, 0])))
    # ZOH of the same G(s) through another realisation: 1e-7 of the output scale
    np.testing.assert_allclose(y, model.simulate(U_TEST), rtol=0, atol=1e-7 * np.max(np.abs(y)))
    ns: dict[str, object] = {}
    exec(python_snippet(model), ns)
    y_ctl = np.ravel(control.forced_response(ns["sys_d"], U=U_TEST).outputs)  # type: ignore[call-overload]
    np.testing.assert_allclose(y_ctl, model.simulate(U_TEST), rtol=0, atol=1e-7 * np.max(np.abs(y)))


def test_hw_linear_block_and_maps_are_exported_and_narx_is_refused() -> None:
    model = identify("hw", u=U, y=Y, dt_s=DT, nb=3, nf=2, nk=2, max_nfev=10)
    m = _loaded(model)
    assert m["b"].shape == (1, 5) and m["f"].shape == (1, 3) and m["input_breakpoints"].size == 10
    # inside the breakpoint range the maps are plain interpolation: rebuild the model from the file
    x_in, v_in = np.ravel(m["input_breakpoints"]), np.ravel(m["input_values"])
    x_out, v_out = np.ravel(m["output_breakpoints"]), np.ravel(m["output_values"])
    u = np.clip(U_TEST, x_in[0], x_in[-1]) * 0.9
    w = scipy.signal.lfilter(m["b"][0], m["f"][0], np.interp(u, x_in, v_in))
    inside = (w > x_out[0]) & (w < x_out[-1])
    assert inside.mean() > 0.95
    np.testing.assert_allclose(np.interp(w, x_out, v_out)[inside], model.simulate(u)[inside], rtol=0, atol=1e-9)
    narx = identify("narx", u=U[:1000], y=Y[:1000], dt_s=DT, nonlinearity="linear")
    with pytest.raises(ConfigError, match="format"):
        mat_variables(narx)
