"""FASTRAK record encoding and the streaming parser: layout, resynchronisation, and a
hypothesis property (every valid record out, nothing else, whatever the noise)."""

import re
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gesture_prims import InputError
from gesture_prims.ingest import (
    STATUS_CHARS,
    RecordParser,
    encode_frames,
    encode_record,
    parse_records,
    record_arrays,
    record_length,
)
from gesture_prims.ingest._commands import QUANTITIES

FORMATS = ["ascii", "binary"]
HEADER = re.compile(b"0[1-4][" + re.escape(STATUS_CHARS) + b"]")


def test_ascii_record_layout():
    rec = encode_record(3, (12.345, -3.0, 100.0), (10.0, -20.5, 179.99))
    assert rec == b"03   12.35  -3.00 100.00  10.00 -20.50 179.99\r\n"
    assert len(rec) == record_length("ascii", (2, 4, 1)) == 47


def test_binary_record_layout():
    rec = encode_record(2, (1.5, -2.0, 3.25), (90.0, -45.0, 0.5), format="binary", status="D")
    assert rec[:3] == b"02D" and rec[-2:] == b"\r\n"
    assert struct.unpack("<6f", rec[3:27]) == (1.5, -2.0, 3.25, 90.0, -45.0, 0.5)
    assert len(rec) == record_length("binary", (2, 4, 1)) == 29


def test_other_output_lists():
    rec = encode_record(1, None, (1.0, 2.0, 3.0), items=(4, 0, 1))
    assert rec == b"01    1.00   2.00   3.00 \r\n"
    (got,) = parse_records(rec, items=(4, 0, 1))
    assert got.position is None and got.angles == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_and_byte_by_byte(fmt):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-200, 200, (20, 3))
    ang = rng.uniform([-180, -90, -180], [180, 90, 180], (20, 3))
    stream = b"".join(
        encode_record(1 + i % 4, pos[i], ang[i], format=fmt, status=" DE"[i % 3]) for i in range(20)
    )
    records = parse_records(stream, fmt)
    assert [r.station for r in records] == [1 + i % 4 for i in range(20)]
    assert [r.status for r in records] == [" DE"[i % 3] for i in range(20)]
    tol = 0.005 + 1e-9 if fmt == "ascii" else 1e-4
    np.testing.assert_allclose([r.position for r in records], pos, atol=tol)
    np.testing.assert_allclose([r.angles for r in records], ang, atol=tol)
    parser = RecordParser(fmt)
    one_by_one = []
    for k in range(len(stream)):
        one_by_one += parser.feed(stream[k : k + 1])
    one_by_one += parser.flush()
    assert one_by_one == records
    assert [r.offset for r in records] == [i * parser.length for i in range(20)]
    assert parser.skipped == 0 and parser.offset == len(stream)


@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_record_then_record(fmt):
    a = encode_record(1, (1, 2, 3), (4, 5, 6), format=fmt)
    b = encode_record(2, (10.01, -20.02, 30.03), (40.04, -50.05, 60.06), format=fmt)
    c = encode_record(3, (-7, 8, -9), (1, -2, 3), format=fmt)
    for h in range(1, len(b)):
        got = parse_records(a + b[:h] + c, fmt)
        assert [r.raw for r in got] == [a, c], h


def test_non_data_records_and_inactive_stations_are_skipped():
    status = b"21S3F6    F3F    4.05" + b"x" * 32 + b"\r\n"
    recs = [encode_record(s, (s, s, s), (s, s, s)) for s in (1, 2, 3, 4)]
    stream = (
        status
        + recs[0]
        + b"21l1111\r\n"
        + recs[1]
        + b"2 E*ERROR*Q*ERROR* EC -99\r\n"
        + recs[2]
        + recs[3]
    )
    got = parse_records(stream, stations=(1, 3))
    assert [r.raw for r in got] == [recs[0], recs[2]]


def test_malformed_fields_are_rejected():
    good = encode_record(1, (1, 2, 3), (4, 5, 6))
    bad = [
        good.replace(b"1.00", b"1,00"),  # not a number
        good[:-2] + b"\n\r",  # no CR LF
        good.replace(b"01 ", b"01#"),  # error code not a space or a letter
        good.replace(b"   5.00", b" 95.00 "),  # misplaced point
        encode_record(1, (1, 2, 3), (4, 95.0, 6)),  # elevation beyond 90
    ]
    for rec in bad:
        assert parse_records(rec) == [], rec
    nan = encode_record(1, (np.nan, 2, 3), (4, 5, 6), format="binary")
    assert parse_records(nan, "binary") == []


def test_binary_phantom_from_truncation_is_not_emitted():
    """A cut binary record plus the start of the next can pass every check by chance; the
    parser must return the complete record, not the phantom."""
    rng = np.random.default_rng(1)
    h = 10
    length = record_length("binary")
    for _ in range(100_000):
        cut = encode_record(1, rng.uniform(-50, 50, 3), rng.uniform(-50, 50, 3), format="binary")[
            :h
        ]
        # the next record's azimuth bytes 2, 3 are CR LF: where the phantom needs them
        az = struct.unpack("<f", bytes([*rng.integers(0, 256, 2), 0x0D, 0x0A]))[0]
        nxt = encode_record(
            2,
            rng.uniform(-500, 500, 3),
            (az, *rng.uniform([-90, -180], [90, 180])),
            format="binary",
        )
        phantom = cut + nxt[: length - h]
        if parse_records(phantom, "binary"):
            break
    else:
        pytest.fail("no phantom found")
    assert parse_records(phantom, "binary")[0].raw == phantom  # valid on its own
    before = encode_record(3, (1, 2, 3), (4, 5, 6), format="binary")
    got = parse_records(before + cut + nxt + before, "binary")
    assert [r.raw for r in got] == [before, nxt, before]


def test_encode_frames_is_encode_record_per_station():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-1100, 1100, (200, 3, 3))
    ang = rng.uniform(-180, 180, (200, 3, 3))
    # ties at the rounding digit, values that round to -0.00, the clipping limits
    pos[:4] = np.array(
        [
            [0.125, -0.005, 999.995],
            [-999.995, 1000.0, -0.001],
            [0.005, 2.675, -2.675],
            [1e-9, -1e-9, 999.99],
        ]
    )[:, None, :]
    ang[:3] = np.array([-0.004, 179.995, -89.995])
    frames = encode_frames((1, 2, 4), pos, ang)
    expected = [
        b"".join(encode_record(s, pos[t, i], ang[t, i]) for i, s in enumerate((1, 2, 4)))
        for t in range(200)
    ]
    assert frames == expected
    only_angles = encode_frames((3,), None, ang[:, :1], items=(4, 0, 1))
    assert only_angles == [encode_record(3, None, ang[t, 0], items=(4, 0, 1)) for t in range(200)]
    with pytest.raises(InputError, match="position"):
        encode_frames((1,), None, ang[:, :1])


def _assert_same_records(arrays, records):
    """`record_arrays` and `parse_records` agree, bit for bit (the same doubles as
    float() of the fields)."""
    assert arrays.offset.tolist() == [r.offset for r in records]
    assert arrays.station.tolist() == [r.station for r in records]
    assert arrays.status.tolist() == [r.status for r in records]
    assert arrays.lengths.tolist() == [len(r.raw) for r in records]
    for q in QUANTITIES:
        got = arrays.values.get(q)
        values = [getattr(r, q) for r in records]
        if got is None:
            assert all(v is None for v in values), q
            continue
        width = got.shape[1]
        expected = np.array(
            [np.full(width, np.nan) if v is None else np.atleast_1d(v) for v in values], float
        ).reshape(-1, width)
        assert np.array_equal(got, expected, equal_nan=True), q


def test_record_arrays_on_a_long_noisy_stream():
    rng = np.random.default_rng(4)
    pos = rng.uniform(-300, 300, (500, 4, 3))
    ang = rng.uniform([-185, -95, -185], [185, 95, 185], (500, 4, 3))  # some implausible
    stream = bytearray(b"".join(encode_frames((1, 2, 3, 4), pos, ang)))
    for k in rng.integers(0, len(stream), 300):
        stream[k] = int(rng.choice(list(b"0123 .-+\r\nDx")))
    stream = bytes(stream)
    records = parse_records(stream)
    assert 1000 < len(records) < 2000
    _assert_same_records(record_arrays(stream), records)
    short = encode_record(1, None, (1.0, 2.0, 3.0), items=(4, 0, 1)) * 3
    _assert_same_records(
        record_arrays(short, items=(4, 0, 1)), parse_records(short, items=(4, 0, 1))
    )
    assert record_arrays(b"").offset.shape == (0,)


def test_bad_settings_raise_input_error():
    with pytest.raises(InputError, match=r"unsupported output-list item\(s\) \[8\]"):
        RecordParser(items=(2, 4, 8))
    with pytest.raises(InputError, match="format"):
        RecordParser(format="hex")
    with pytest.raises(InputError, match="stations"):
        RecordParser(stations=(0, 1))
    with pytest.raises(InputError, match="at least one"):
        RecordParser(items=())
    with pytest.raises(InputError, match="at most 254 bytes"):
        RecordParser(items=(61,) * 5)  # 5 x 52 bytes
    with pytest.raises(InputError, match="at most 32 items"):
        RecordParser(items=(0,) * 33)
    with pytest.raises(InputError, match=r"no output list for station\(s\) \[2\]"):
        RecordParser(items={1: (2, 4)}, stations=(1, 2))


# -- the property ---------------------------------------------------------------------

coord = st.floats(-999.99, 999.99, allow_nan=False)
records = st.builds(
    lambda s, p, a, status: (s, p, a, status),
    st.integers(1, 4),
    st.tuples(coord, coord, coord),
    st.tuples(st.floats(-180, 180), st.floats(-90, 90), st.floats(-180, 180)),
    st.sampled_from([chr(c) for c in STATUS_CHARS]),
)
record_like = st.text(alphabet="0123456789. -+\r\n", max_size=60).map(str.encode)
noise = st.one_of(st.binary(max_size=60), record_like)


def _clean(data: bytes) -> bytes:
    """Noise never holds '0' followed by a station digit (it could start a record)."""
    return re.sub(rb"0(?=[1-4])", b"o", data)


@st.composite
def streams(draw, fmt):
    """(stream, the records in it): noise, records, truncated records before records."""
    parts, expected = [_clean(draw(noise))], []
    for _ in range(draw(st.integers(0, 10))):
        s, p, a, status = draw(records)
        rec = encode_record(s, p, a, format=fmt, status=status)
        if draw(st.booleans()):
            s2, p2, a2, status2 = draw(records)
            other = encode_record(s2, p2, a2, format=fmt, status=status2)
            if fmt == "binary":
                assume(not HEADER.search(other, 1))
            parts.append(other[: draw(st.integers(1, len(other) - 1))])
        if fmt == "binary":
            assume(not HEADER.search(rec, 1))
        parts.append(rec)
        expected.append(rec)
        parts.append(_clean(draw(noise)))
    return b"".join(parts), expected


@pytest.mark.parametrize("fmt", FORMATS)
def test_property_every_record_and_nothing_else(fmt):
    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(data=st.data())
    def check(data):
        stream, expected = data.draw(streams(fmt))
        cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
        parser = RecordParser(fmt)
        got = []
        for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
            got += parser.feed(stream[lo:hi])
        got += parser.flush()
        assert [r.raw for r in got] == expected
        assert parser.skipped == len(stream) - len(expected) * parser.length
        for r in got:
            assert stream[r.offset : r.offset + parser.length] == r.raw

    check()


@st.composite
def ascii_streams_any_noise(draw):
    """(stream, expected): unrestricted noise, which may hold record headers; expected
    are the records plus any well-formed record lying wholly inside a noise segment."""
    parts, expected = [], []
    for k in range(draw(st.integers(0, 10)) + 1):
        if k:
            s, p, a, status = draw(records)
            rec = encode_record(s, p, a, status=status)
            if draw(st.booleans()):
                other = encode_record(
                    *draw(st.tuples(st.integers(1, 4), st.just((1, 2, 3)), st.just((4, 5, 6))))
                )
                parts.append(other[: draw(st.integers(1, len(other) - 1))])
            parts.append(rec)
            expected.append(rec)
        junk = draw(st.one_of(noise, st.sampled_from([b"01 ", b"02D  12.", b"03 \r\n"])))
        parts.append(junk)
        expected += [r.raw for r in parse_records(junk)]
    return b"".join(parts), expected


@settings(max_examples=150, deadline=None)
@given(case=ascii_streams_any_noise(), data=st.data())
def test_property_ascii_loses_nothing_to_any_noise(case, data):
    """ASCII needs no clean noise: a window that overlaps a real record never validates,
    so noise can neither hide a record nor fuse with one."""
    stream, expected = case
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    parser = RecordParser("ascii")
    got = []
    for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += parser.feed(stream[lo:hi])
    assert [r.raw for r in got + parser.flush()] == expected


@settings(max_examples=100, deadline=None)
@given(case=ascii_streams_any_noise())
def test_property_record_arrays_is_parse_records_ascii(case):
    stream, _ = case
    _assert_same_records(record_arrays(stream), parse_records(stream))


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_property_record_arrays_is_parse_records_binary(data):
    stream, _ = data.draw(streams("binary"))
    _assert_same_records(record_arrays(stream, "binary"), parse_records(stream, "binary"))
