"""Measured datasets: read a table from a file, check it, map its channels, preprocess it.

A dataset is a :class:`~engine_core.datasets.table.Table`: named 1-D float64 channels
on one uniform time grid (``time_s``), each with a unit.  Readers (:mod:`.readers`)
turn CSV, Parquet and ASAM MDF4 files into a table and refuse what cannot be one with a
:class:`~engine_core.errors.DatasetError` naming the problem; :mod:`.preprocess` turns a
table plus a :class:`~engine_core.datasets.mapping.ChannelMapping` into estimation and
validation records, recording each step; :mod:`.export` writes tables as MDF4 and
MATLAB ``.mat``.
"""

from engine_core.datasets.mapping import BenchParameters, ChannelMapping
from engine_core.datasets.readers import SUPPORTED_EXTENSIONS, read_table
from engine_core.datasets.table import Table, check_table

__all__ = ["SUPPORTED_EXTENSIONS", "BenchParameters", "ChannelMapping", "Table", "check_table", "read_table"]
