"""engine_core.datasets.readers on hand-written CSV files: one bad cell refuses the upload, a text column is skipped."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine_core import DatasetError, read_table


def _write(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("n_rows", [10, 300_000])  # one parse block, and a bad cell far past pyarrow's first block
def test_one_non_numeric_cell_refuses_the_file_naming_column_row_and_value(tmp_path: Path, n_rows: int) -> None:
    bad_k = n_rows - 3
    rows = [f"{k * 0.01:.2f},{'1O.5' if k == bad_k else k},{2 * k}" for k in range(n_rows)]
    path = _write(tmp_path, ["time_s [s],throttle_deg [deg],torque_nm [Nm]", *rows])
    with pytest.raises(DatasetError) as err:
        read_table(path, "log.csv")
    # row as in the file: the header is row 1, data row k (from 0) is row k + 2
    line_no = bad_k + 2
    assert path.read_text().splitlines()[line_no - 1].split(",")[1] == "1O.5"
    assert err.value.field == "throttle_deg"
    assert f"non-numeric value '1O.5' in row {line_no} of the file" in err.value.message


def test_a_text_column_is_still_skipped_with_a_note(tmp_path: Path) -> None:
    # a comment column with one number in it is text (most cells are not numbers): skipped, the rest kept
    rows = [f"{k * 0.01:.2f},{k},{'42' if k == 3 else f'gear {k % 3}'}" for k in range(20)]
    table = read_table(_write(tmp_path, ["time_s,u,comment", *rows]), "log.csv")
    assert list(table.channels) == ["u"] and table.notes == ("text column(s) skipped: comment",)
    np.testing.assert_array_equal(table.channels["u"], np.arange(20.0))
