"""Limit-flag events: one per episode, the same however the samples arrive in blocks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.plant import layout as L
from engine_core.simulation import FlagEvents

DT_S = 1e-3


def _flags(on_spans_ms: list[tuple[int, int]], n: int, bit: int = L.FLAG_CURRENT_CLAMP) -> np.ndarray:
    f = np.zeros(n)
    for a, b in on_spans_ms:
        f[a:b] = bit
    return f


def test_a_chattering_clamp_is_one_event_and_a_later_one_another() -> None:
    t = np.arange(3000) * DT_S
    # on for 2 ms every 5 ms over 0.1-0.2 s (the review saw 32 events in 0.11 s), then again at 1.5 s
    spans = [(k, k + 2) for k in range(100, 200, 5)] + [(1500, 1600)]
    events = FlagEvents().feed(t, _flags(spans, len(t)))
    assert [(e["kind"], e["time_s"]) for e in events] == [("current_clamp", 0.1), ("current_clamp", 1.5)]


def test_every_flag_is_its_own_stream() -> None:
    t = np.arange(100) * DT_S
    f = _flags([(10, 20)], 100, L.FLAG_OVERSPEED_WARNING) + _flags([(15, 16)], 100, L.FLAG_TRIP)
    assert [e["kind"] for e in FlagEvents().feed(t, f)] == ["overspeed_warning", "trip"]


def test_min_off_must_be_positive() -> None:
    with pytest.raises(ValueError, match="min_off_s"):
        FlagEvents(0.0)


@settings(max_examples=60, deadline=None)
@given(
    bits=st.lists(
        st.sampled_from([0, L.FLAG_CURRENT_CLAMP, L.FLAG_VOLTAGE_CLAMP | L.FLAG_CURRENT_CLAMP]), min_size=1, max_size=400
    ),
    cuts=st.lists(st.integers(min_value=1, max_value=399), max_size=8),
    min_off_s=st.sampled_from([0.0015, 0.01, 0.05]),
)
def test_events_do_not_depend_on_the_blocks(bits: list[int], cuts: list[int], min_off_s: float) -> None:
    # oracle: the whole record at once; property: any split into blocks gives the same events
    f = np.repeat(np.array(bits, dtype=float), 3)
    t = np.arange(len(f)) * DT_S
    whole = FlagEvents(min_off_s).feed(t, f)
    split = FlagEvents(min_off_s)
    edges = [0, *sorted(c for c in set(cuts) if c < len(f)), len(f)]
    pieces = [e for a, b in itertools.pairwise(edges) for e in split.feed(t[a:b], f[a:b])]
    assert sorted(pieces, key=lambda e: (e["time_s"], e["kind"])) == sorted(whole, key=lambda e: (e["time_s"], e["kind"]))
