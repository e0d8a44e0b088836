"""Write named channels as ASAM MDF4 or MATLAB ``.mat`` (units and metadata included)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import scipy.io


def write_mf4(path: Path, channels: dict[str, np.ndarray], units: dict[str, str], metadata_json: str) -> None:
    """One MDF4 channel group on ``channels["time_s"]`` as master; ``metadata_json`` in the header comment.

    Read back with ``asammdf.MDF(path)``; :func:`engine_core.datasets.readers.mf4_metadata`
    returns the metadata text.
    """
    from asammdf import MDF, Signal

    t = np.asarray(channels["time_s"], dtype=np.float64)
    mdf = MDF(version="4.10")
    signals = [Signal(np.asarray(v), t, name=n, unit=units.get(n, "")) for n, v in channels.items() if n != "time_s"]
    mdf.append(signals, comment="EngineBench")
    mdf.header.comment = metadata_json
    mdf.save(path, overwrite=True)
    mdf.close()


#: MATLAB's longest variable or struct field name (``namelengthmax``).
MATLAB_NAME_MAX = 63


def mat_bytes(variables: dict[str, object]) -> bytes:
    """A MATLAB v5 ``.mat`` file (``scipy.io.savemat``, readable by MATLAB and ``scipy.io.loadmat``)."""
    buf = io.BytesIO()
    # long_field_names: struct fields up to MATLAB's 63 characters (scipy's default stops at 31)
    scipy.io.savemat(buf, variables, do_compression=True, oned_as="column", long_field_names=True)
    return buf.getvalue()


def table_mat_bytes(channels: dict[str, np.ndarray], units: dict[str, str], metadata_json: str) -> bytes:
    """A MATLAB ``.mat`` file of the channels as column vectors, their units and the metadata.

    Names are MATLAB identifiers (other characters become ``_``); ``units`` is a struct with
    the same names, ``metadata`` the JSON text.
    """

    def ident(name: str) -> str:
        s = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
        return (s if s[:1].isalpha() else "x" + s)[:MATLAB_NAME_MAX]

    names: dict[str, str] = {}
    for n in channels:
        key, k = ident(n), 1
        while key in names:  # two names cut to the same 63 characters: number the later one
            k += 1
            key = ident(n)[: MATLAB_NAME_MAX - len(str(k)) - 1] + f"_{k}"
        names[key] = n
    return mat_bytes(
        {
            **{k: np.asarray(channels[n], dtype=np.float64) for k, n in names.items()},
            "units": {k: units.get(n, "-") for k, n in names.items()},
            "metadata": metadata_json,
        }
    )
