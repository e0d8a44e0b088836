"""Previews of a run's inputs before it runs: the throttle and load signals a form describes.

The web forms draw these instead of recomputing the signals in the browser, so the preview is
the very signal the run will use (the same functions, the same automatic excitation amplitude).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from engine_core.config import AnyRunConfig, BenchConfig, CruiseConfig, IdentificationConfig
from engine_core.errors import ConfigError
from engine_core.simulation import bench_inputs, load_signal
from engine_core.units import CONTROL_PERIOD_S

#: Most points per channel a preview returns (min/max pairs keep the envelope of fast signals).
MAX_PREVIEW_POINTS = 4000


class InputPreview(BaseModel):
    """A run's input signals on a common time base, decimated for drawing."""

    model_config = ConfigDict(frozen=True)

    time_s: list[float]
    channels: dict[str, list[float]] = Field(description="throttle_cmd_deg and/or load_torque_nm, setpoint_rpm")
    units: dict[str, str]
    amplitude_deg: float | None = Field(default=None, description="excitation amplitude of an identification run [deg]")
    automatic_amplitude: bool = Field(default=False, description="the amplitude was chosen from the plant's static gain")
    note: str = ""


def _envelope(t: np.ndarray, channels: dict[str, np.ndarray], max_points: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Min/max per bucket of ``max_points // 2`` buckets (the drawing keeps every peak)."""
    n = len(t)
    if n <= max_points:
        return t, channels
    edges = np.linspace(0, n, max_points // 2 + 1).astype(int)
    t_out = np.repeat(t[edges[:-1]], 2)
    out = {}
    for name, y in channels.items():
        lo = np.minimum.reduceat(y, edges[:-1])
        hi = np.maximum.reduceat(y, edges[:-1])
        out[name] = np.column_stack((lo, hi)).ravel()
    return t_out, out


def preview_inputs(config: AnyRunConfig, *, max_points: int = MAX_PREVIEW_POINTS) -> InputPreview:
    """The input signals ``config`` will drive the bench with.

    Raises
    ------
    ConfigError
        For a kind whose inputs are not a fixed signal (live, validation, paper).
    """
    amplitude, automatic, note = None, False, ""
    if isinstance(config, BenchConfig):
        inputs = bench_inputs(config, CONTROL_PERIOD_S)
        t = inputs.time_s
        channels = {
            "throttle_cmd_deg": inputs.throttle_cmd_deg,
            "load_torque_nm": inputs.load_torque_nm,
            "setpoint_rpm": inputs.setpoint_rpm,
        }
        units = {"throttle_cmd_deg": "deg", "load_torque_nm": "Nm", "setpoint_rpm": "rpm"}
    elif isinstance(config, IdentificationConfig):
        from engine_core.identification.experiment import default_amplitude_deg, excitation_signal

        given = config.excitation.amplitude_deg
        automatic = given is None
        amplitude = default_amplitude_deg(config) if given is None else given
        t = np.arange(round(config.excitation.duration_s / CONTROL_PERIOD_S)) * CONTROL_PERIOD_S
        channels = {"throttle_cmd_deg": config.throttle_deg + excitation_signal(config, "estimation", t, amplitude)}
        units = {"throttle_cmd_deg": "deg"}
        note = "estimation record; the held-out chirp sweeps the same band downwards"
    elif isinstance(config, CruiseConfig):
        t = np.arange(round(config.duration_s / CONTROL_PERIOD_S)) * CONTROL_PERIOD_S
        channels = {"load_torque_nm": load_signal(config.load, t)}
        units = {"load_torque_nm": "Nm"}
    else:
        raise ConfigError(
            "kind", f"{config.kind!r} runs have no fixed input signal to preview; bench, identification and cruise do"
        )
    t_out, ch_out = _envelope(t, channels, max_points)
    return InputPreview(
        time_s=t_out.tolist(),
        channels={k: v.tolist() for k, v in ch_out.items()},
        units=units,
        amplitude_deg=None if amplitude is None else float(amplitude),
        automatic_amplitude=automatic,
        note=note,
    )
