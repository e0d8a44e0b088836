"""Free text fields: every C0 control character and DEL refused, tab/LF/CR only in multi-line text."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ValidationError

from engine_core.text import MultiLineText, SingleLineText, multi_line_text, single_line_text, spreadsheet_safe

CONTROL = [chr(c) for c in range(0x20)] + ["\x7f"]
LINE_BREAKS = ["\t", "\n", "\r"]


class Doc(BaseModel):
    label: SingleLineText = ""
    notes: MultiLineText = ""


@pytest.mark.parametrize("ch", CONTROL)
def test_single_line_text_refuses_every_control_character(ch: str) -> None:
    with pytest.raises(ValueError, match=f"U\\+{ord(ch):04X} at position 3"):
        single_line_text("abc" + ch)
    with pytest.raises(ValidationError) as exc:
        Doc(label="abc" + ch)
    assert exc.value.errors()[0]["loc"] == ("label",)


@pytest.mark.parametrize("ch", [c for c in CONTROL if c not in LINE_BREAKS])
def test_multi_line_text_refuses_control_characters_but_line_breaks(ch: str) -> None:
    with pytest.raises(ValueError, match=f"U\\+{ord(ch):04X}"):
        multi_line_text("a\nb" + ch)


def test_ordinary_and_unicode_text_passes_unchanged() -> None:
    assert single_line_text("Drehmoment 60 N·m — µs ✓") == "Drehmoment 60 N·m — µs ✓"
    assert multi_line_text("line 1\r\n\tline 2\n") == "line 1\r\n\tline 2\n"
    assert Doc(label="ok", notes="a\nb").notes == "a\nb"


INVISIBLE = [chr(c) for c in (*range(0x202A, 0x202F), *range(0x2066, 0x206A), 0x200B, 0x200C, 0x200D, 0xFEFF)]


@pytest.mark.parametrize("ch", INVISIBLE)
def test_single_line_text_refuses_bidi_and_zero_width_characters(ch: str) -> None:
    kind = "bidirectional control" if ord(ch) >= 0x2020 and ord(ch) != 0xFEFF else "zero-width"
    with pytest.raises(ValueError, match=f"{kind} character U\\+{ord(ch):04X} at position 4"):
        single_line_text("run_" + ch + "gpj.csv")
    with pytest.raises(ValidationError) as exc:
        Doc(label="a" + ch)
    assert exc.value.errors()[0]["loc"] == ("label",)
    assert multi_line_text("emoji \u200d joiner") == "emoji \u200d joiner"  # notes keep them (emoji sequences)


@pytest.mark.parametrize("code", [0x80, 0x85, 0x9B, 0x9F])
def test_single_line_text_refuses_c1_controls(code: int) -> None:
    with pytest.raises(ValueError, match=f"control character U\\+{code:04X}"):
        single_line_text("x" + chr(code))


# found by the security review: marks, the word joiner, the soft hyphen and the line separator
# passed; the rule is now the Unicode category (Cf format, Zl/Zp separators), not a hand-kept list
MORE_INVISIBLE = {
    0x200E: "bidirectional control",
    0x200F: "bidirectional control",
    0x061C: "bidirectional control",
    0x2060: "zero-width",
    0x00AD: "zero-width",
    0x180E: "invisible format",
    0x2028: "line separator",
    0x2029: "paragraph separator",
    0xE0041: "invisible format",  # a tag character
}


@pytest.mark.parametrize("code", sorted(MORE_INVISIBLE))
def test_single_line_text_refuses_every_format_character_and_separator(code: int) -> None:
    kind = MORE_INVISIBLE[code]
    with pytest.raises(ValueError, match=f"{kind}( character)? U\\+{code:04X} at position 2"):
        single_line_text("ab" + chr(code) + "c")


@pytest.mark.parametrize("cell", ['=HYPERLINK("http://evil.example","x")', "+1-1", "-2+3", "@SUM(1)", "\tx", "\rx"])
def test_a_formula_in_an_exported_text_cell_is_shown_as_text(cell: str) -> None:
    assert spreadsheet_safe(cell) == "'" + cell


def test_ordinary_text_cells_are_exported_unchanged() -> None:
    assert [spreadsheet_safe(c) for c in ("admin1", "speed [rpm]", "", "a=b")] == ["admin1", "speed [rpm]", "", "a=b"]
