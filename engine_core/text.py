"""Free text fields (labels, names, notes): no control characters.

A control character in a label or a note is never typed by a person: it is a pasted
binary, a terminal escape sequence or an attempt to forge lines in a log or a CSV export.
:data:`SingleLineText` refuses every C0 control character (NUL included), DEL and the C1
controls (U+0080-U+009F); :data:`MultiLineText` allows tab, line feed and carriage return,
for notes that span lines.

Single-line text (labels, names, file names, channel names) also refuses every invisible
format character (Unicode category Cf) and the line and paragraph separators (U+2028, U+2029):
the bidirectional marks, embeddings, overrides and isolates (U+200E, U+200F, U+061C,
U+202A-U+202E, U+2066-U+2069), which reorder what is displayed ("run_\u202egpj.csv" shows as
"run_vsc.jpg"), and the zero-width space, joiners, word joiner, soft hyphen and byte-order mark
(U+200B-U+200D, U+2060, U+00AD, U+FEFF), which make two different names print the same.
"""

from __future__ import annotations

import difflib
import re
import unicodedata
from collections.abc import Iterable
from typing import Annotated

from pydantic import AfterValidator

_ASCII_CONTROL = re.compile("[\x00-\x1f\x7f]")
#: Unicode categories refused in single-line text: controls, format characters, separators, surrogates.
_SINGLE_LINE_CATEGORIES = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs"})
_BIDI = re.compile("[\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")
_ZERO_WIDTH = re.compile("[\u00ad\u200b-\u200d\u2060\ufeff]")
_MULTI_LINE_BAD = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def _kind(ch: str) -> str:
    if _BIDI.match(ch):
        return "bidirectional control character"
    if _ZERO_WIDTH.match(ch):
        return "zero-width character"
    category = unicodedata.category(ch)
    return {"Cf": "invisible format character", "Zl": "line separator", "Zp": "paragraph separator"}.get(
        category, "control character"
    )


def _refuse(text: str, at: int, allowed: str) -> None:
    ch = text[at]
    raise ValueError(f"{_kind(ch)} U+{ord(ch):04X} at position {at} is not allowed{allowed}")


def single_line_text(text: str) -> str:
    """``text`` unchanged, or ``ValueError`` naming the first control, bidi, zero-width or other invisible character."""
    allowed = " (a single line: no tab or newline either)"
    if text.isascii():
        found = _ASCII_CONTROL.search(text)
        if found is not None:
            _refuse(text, found.start(), allowed)
        return text
    for at, ch in enumerate(text):
        if unicodedata.category(ch) in _SINGLE_LINE_CATEGORIES:
            _refuse(text, at, allowed)
    return text


def multi_line_text(text: str) -> str:
    """``text`` unchanged, or ``ValueError`` naming the first control character other than tab, LF, CR."""
    found = _MULTI_LINE_BAD.search(text)
    if found is not None:
        _refuse(text, found.start(), " (tab and newlines are)")
    return text


def spreadsheet_safe(text: str) -> str:
    """A text cell for a CSV export that a spreadsheet shows as text, never runs as a formula.

    A cell starting with ``=``, ``+``, ``-``, ``@``, tab or CR is a formula to Excel and LibreOffice
    (``=HYPERLINK(...)`` in a typed user name or a channel header); it gets a leading apostrophe,
    which the spreadsheet hides.  Numbers are written by the exports themselves and never pass here.
    """
    return "'" + text if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text


SingleLineText = Annotated[str, AfterValidator(single_line_text)]
MultiLineText = Annotated[str, AfterValidator(multi_line_text)]


def did_you_mean(key: str, known: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for an unknown field ``key`` among ``known`` field names, or ``""``.

    A known name that is ``key`` plus a unit suffix wins (``inertia`` -> ``inertia_kgm2``), else the
    closest spelling (difflib ratio >= 0.75); ``key`` itself is never suggested.
    """
    names = [n for n in known if n != key]
    close = [n for n in names if n.startswith(key + "_")][:1] or difflib.get_close_matches(key, names, n=1, cutoff=0.75)
    return f"; did you mean {close[0]!r}?" if close else ""
