"""Register encoding and request batching."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hal.codec import MAX_READ_REGISTERS, Span, decode, encode, plan_batches
from hal.errors import BadReply, HalError


@pytest.mark.parametrize(
    ("value", "data_type", "words"),
    [
        (-60.0, "int16", [0xFDA8]),
        (150.0, "int16", [1500]),
        (0.0, "uint16", [0]),
        (-1.0, "int32", [0xFFFF, 0xFFF6]),
    ],
)
def test_known_encodings_at_0_1_kpa_per_count(value: float, data_type: str, words: list[int]) -> None:
    assert encode(value, data_type, 0.1, 0.0) == words
    assert decode(words, data_type, 0.1, 0.0) == pytest.approx(value)


def test_float32_word_order() -> None:
    big = encode(12.5, "float32", 1.0, 0.0, "big")
    assert big == [0x4148, 0x0000]
    assert encode(12.5, "float32", 1.0, 0.0, "little") == [0x0000, 0x4148]
    assert decode([0x0000, 0x4148], "float32", 1.0, 0.0, "little") == 12.5


@given(
    st.floats(-3000, 3000), st.sampled_from(["int16", "int32", "float32"]), st.sampled_from(["big", "little"])
)
def test_round_trip_within_half_a_count(value: float, data_type: str, order: str) -> None:
    words = encode(value, data_type, 0.1, 0.0, order)
    assert all(0 <= w <= 0xFFFF for w in words)
    assert decode(words, data_type, 0.1, 0.0, order) == pytest.approx(value, abs=0.05 + 1e-4 * abs(value))


def test_out_of_range_and_non_finite_are_refused() -> None:
    with pytest.raises(HalError, match="does not fit int16"):
        encode(5000.0, "int16", 0.1, 0.0)
    with pytest.raises(HalError, match="finite"):
        encode(float("nan"), "int16", 0.1, 0.0)
    with pytest.raises(BadReply):
        decode([0x7FC0, 0x0000], "float32", 1.0, 0.0)  # NaN is not a pressure
    with pytest.raises(BadReply):
        decode([70000], "int16", 0.1, 0.0)


def test_contiguous_spans_become_one_request_and_gaps_split() -> None:
    spans = [Span(i, 1, i) for i in range(9)]
    assert [(b.start, b.count) for b in plan_batches(spans, MAX_READ_REGISTERS)] == [(0, 9)]
    spans = [Span(0, 2, "a"), Span(2, 2, "b"), Span(10, 1, "c"), Span(11, 1, "d")]
    assert [(b.start, b.count) for b in plan_batches(spans, 125)] == [(0, 4), (10, 2)]
    assert [(b.start, b.count) for b in plan_batches([Span(i, 1, i) for i in range(300)], 125)] == [
        (0, 125),
        (125, 125),
        (250, 50),
    ]


@given(st.lists(st.tuples(st.integers(0, 400), st.integers(1, 2)), max_size=40, unique_by=lambda t: t[0]))
def test_batches_cover_every_span_once_and_respect_the_limit(raw: list[tuple[int, int]]) -> None:
    # drop overlapping spans (rig.toml refuses them)
    spans, used = [], set()
    for start, count in sorted(raw):
        cells = set(range(start, start + count))
        if cells & used:
            continue
        used |= cells
        spans.append(Span(start, count, start))
    batches = plan_batches(spans, 125)
    covered = [s for b in batches for s in b.spans]
    assert sorted(s.start for s in covered) == sorted(s.start for s in spans)
    for b in batches:
        assert b.count <= 125
        assert b.count == sum(s.count for s in b.spans)  # contiguous: no gap inside a request
