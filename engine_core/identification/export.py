"""A fitted model as MATLAB ``.mat`` variables and as a python-control snippet.

Linear models only (SS, TF, and the linear block plus the two maps of HW); a nonlinear
ARX model has no standard MATLAB form and is exported as its JSON document alone.
Delays are given separately from the rational part, in samples and seconds, as MATLAB's
``InputDelay`` does, and so are the operating point (``u_offset``, ``y_offset``) around
which the model works on deviations.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from engine_core.errors import ConfigError
from engine_core.identification.base import IdentifiedModel


def mat_variables(model: IdentifiedModel) -> dict[str, Any]:
    """Variables of a ``.mat`` file rebuilding ``model`` in MATLAB.

    SS: ``A, B, C, D, Ts`` (delay-free part; ``ss(A,B,C,D,Ts,'InputDelay',InputDelay)``).
    TF: ``num, den`` (continuous, descending powers of s), ``Ts = 0`` and
    ``InputDelay_s``; ``Ts_model`` is the ZOH rate the model is simulated at.
    HW: ``b, f, Ts`` (``idpoly`` OE block), ``input_breakpoints``/``input_values`` and
    ``output_breakpoints``/``output_values`` (piecewise-linear maps).
    Every file has ``method``, ``u_offset``, ``y_offset`` and ``InputDelay`` [samples].

    Raises
    ------
    ConfigError
        For a NARX model (``field = "format"``).
    """
    p = model.to_dict()["params"]
    common: dict[str, Any] = {
        "method": model.method,
        "u_offset": float(model.u_offset),
        "y_offset": float(model.y_offset),
        "InputDelay": int(p.get("input_delay", 0)),
    }
    if model.method == "ss":
        return {
            **common,
            "A": np.array(p["a"]),
            "B": np.array(p["b"]),
            "C": np.array(p["c"]),
            "D": np.array(p["d"]),
            "Ts": float(model.dt_s),
        }
    if model.method == "tf":
        return {
            **common,
            "num": np.array(p["num"], ndmin=2),
            "den": np.array(p["den"], ndmin=2),
            "Ts": 0.0,
            "Ts_model": float(model.dt_s),
            "InputDelay_s": float(common["InputDelay"] * model.dt_s),
        }
    if model.method == "hw":
        return {
            **common,
            "b": np.array(p["b"], ndmin=2),
            "f": np.array(p["f"], ndmin=2),
            "Ts": float(model.dt_s),
            "input_breakpoints": np.array(p["x_in"], dtype=float),
            "input_values": np.array(p["v_in"], dtype=float),
            "output_breakpoints": np.array(p["x_out"], dtype=float),
            "output_values": np.array(p["v_out"], dtype=float),
        }
    raise ConfigError("format", f"a {model.method!r} model has no MATLAB .mat form; export its JSON document")


def python_snippet(model: IdentifiedModel) -> str:
    """Python source that rebuilds the linear part of ``model`` as a python-control system ``sys``."""
    if model.method == "narx":
        raise ConfigError("format", "a 'narx' model is nonlinear and has no python-control form; export its JSON document")
    v = mat_variables(model)

    def arr(x: Any) -> str:
        return repr(np.asarray(x).tolist())

    head = [
        f"# {model.method.upper()} model identified by EngineBench; works on deviations from the operating point",
        f"# u_offset = {v['u_offset']!r}, y_offset = {v['y_offset']!r}: y = y_offset + sys(u - u_offset)",
        "import control",
        "",
    ]
    if model.method == "ss":
        body = [
            f"A = {arr(v['A'])}",
            f"B = {arr(v['B'])}",
            f"C = {arr(v['C'])}",
            f"D = {arr(v['D'])}",
            f"Ts = {v['Ts']!r}  # s",
            f"input_delay = {v['InputDelay']}  # samples",
            "sys = control.ss(A, B, C, D, Ts)",
            "if input_delay:",
            "    sys = sys * control.tf([1.0], [1.0] + [0.0] * input_delay, Ts)  # z^-input_delay",
        ]
    elif model.method == "tf":
        body = [
            f"num = {arr(v['num'][0])}",
            f"den = {arr(v['den'][0])}",
            f"delay_s = {v['InputDelay_s']!r}",
            "sys = control.tf(num, den)  # continuous G(s); the model is G(s) exp(-s delay_s)",
            f"sys_d = control.c2d(sys, {v['Ts_model']!r}, 'zoh')  # the rate the model was fitted at",
            "if delay_s:",
            f"    sys_d = sys_d * control.tf([1.0], [1.0] + [0.0] * {v['InputDelay']}, {v['Ts_model']!r})",
        ]
    else:
        n = max(v["b"].shape[1], v["f"].shape[1])
        b = np.pad(v["b"][0], (0, n - v["b"].shape[1]))
        f = np.pad(v["f"][0], (0, n - v["f"].shape[1]))
        body = [
            f"b = {arr(b)}  # B(q^-1), delay included",
            f"f = {arr(f)}  # F(q^-1)",
            f"Ts = {v['Ts']!r}",
            "sys = control.tf(b, f, Ts)  # linear block B/F; the input and output maps are in the .mat / JSON",
        ]
    return "\n".join(head + body) + "\n"
