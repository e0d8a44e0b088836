"""EngineBench numerics: plant simulator, closed-loop identification and control.

Array convention
----------------
At the boundaries signals are named 1-D ``numpy.ndarray`` channels sampled on a common
time base (``time_s``).  Inside :mod:`engine_core.identification` multi-channel data is
time-major, shape ``(n_samples, n_channels)``.  Every name carries its unit
(``speed_rpm``, ``throttle_deg``, ``torque_nm``).

``engine_core`` imports nothing from ``server``, ``fastapi``, ``sqlmodel`` or ``plotly``.
"""

__version__ = "0.1.0"
