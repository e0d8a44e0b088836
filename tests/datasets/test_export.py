"""MATLAB export of a table: every channel loads back under a valid MATLAB name, long names included."""

from __future__ import annotations

import io
import json

import numpy as np
import scipy.io

from engine_core.datasets.export import MATLAB_NAME_MAX, table_mat_bytes


def test_long_and_colliding_channel_names_export_and_load() -> None:
    # a cruise run's channels are "<controller>__<channel>", 37 characters here: over scipy's default 31
    ch = {
        "time_s": np.arange(5) * 1e-3,
        "gain_scheduled__throttle_command_deg": np.full(5, 3.0),
        "x" * 70: np.zeros(5),
        "x" * 70 + "b": np.ones(5),
    }
    m = scipy.io.loadmat(io.BytesIO(table_mat_bytes(ch, {"gain_scheduled__throttle_command_deg": "deg"}, json.dumps({}))))
    names = [k for k in m if not k.startswith("__") and k not in ("units", "metadata")]
    assert len(names) == 4 and all(len(n) <= MATLAB_NAME_MAX for n in names)
    assert np.allclose(m["gain_scheduled__throttle_command_deg"].ravel(), 3.0)
    assert m["units"]["gain_scheduled__throttle_command_deg"][0, 0][0] == "deg"
    assert sorted(float(m[n].ravel()[0]) for n in names if n.startswith("x")) == [0.0, 1.0]  # both kept, neither overwritten
