"""The whole output list (one item table), the configuration commands the emulator acts
on, and orientation from whichever item carried it."""

import re
import time

import numpy as np
import pytest
import serial
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gesture_prims.ingest import (
    CM_PER_INCH,
    ITEMS,
    STATUS_CHARS,
    FastrakEmulator,
    RecordParser,
    attitude_angles,
    attitude_matrix,
    encode_record,
    list_error,
    load_recording,
    matrix_quaternion,
    parse_records,
    quaternion_matrix,
    record_length,
)
from gesture_prims.ingest._recording import RecordingWriter, recording_meta

HEADER = re.compile(b"0[1-4][" + re.escape(STATUS_CHARS) + b"]")


def test_item_table_sizes():
    """Sizes from the manual's formats (ASCII ``Sxxx.xx`` / ``Sx.xxxx``, IEEE floats)
    and the 16-bit and extended forms."""
    sizes = {code: (item.size("ascii"), item.size("binary")) for code, item in ITEMS.items()}
    assert sizes[0] == sizes[50] == (1, 1) and sizes[1] == sizes[51] == (2, 2)
    for code in (2, 3, 4, 5, 6, 7):
        assert sizes[code] == (21, 12)
    assert sizes[11] == (28, 16) and sizes[16] == (2, 2)
    assert sizes[18] == sizes[19] == (6, 6) and sizes[20] == (8, 8)
    assert sizes[52] == (39, 39) and sizes[61] == (52, 52)
    assert record_length("binary", (2, 11, 0)) == 32  # VRPN's report length
    assert record_length("ascii", (2, 11, 1)) == 54
    assert list_error((2, 9)) is not None and list_error((2, 2, 4)) is None


def test_quantities_encode_as_the_manual_writes_them():
    rot = attitude_matrix(30.0, -20.0, 10.0)
    rec = encode_record(1, (1.5, -2.0, 300.0), rotation=rot, items=(5, 11, 16, 1))
    q = matrix_quaternion(rot)
    assert rec[3:10] == f"{rot[0, 0]:7.4f}".encode() and rec[-4:] == b" 0\r\n"
    assert rec[24:31] == f"{q[0]:7.4f}".encode()
    b16 = encode_record(2, (150.0, -75.0, 0.0), (90.0, -45.0, 0.0), items=(18, 19), format="binary")
    assert b16[3] & 0x80 and not any(b & 0x80 for b in b16[4:])  # the phase bit
    (got,) = parse_records(b16, "binary", (18, 19))
    np.testing.assert_allclose(got.position, (150.0, -75.0, 0.0), atol=300 / 8192)
    np.testing.assert_allclose(got.angles, (90.0, -45.0, 0.0), atol=180 / 8192)
    inches = parse_records(
        encode_record(2, (50.0, 0, 0), items=(18,), units="inches"), items=(18,), units="inches"
    )
    np.testing.assert_allclose(inches[0].position, (50.0, 0, 0), atol=118.11 / 8192)
    ext = encode_record(3, (123.456789, -0.000123, 0.0), items=(52,))
    assert ext[3:16] == b" 1.23457E+02 " and len(ext) == 3 + 39
    # a quaternion that is not of unit length is no quaternion
    assert (
        parse_records(encode_record(1, quaternion=(0.5, 0.5, 0.5, 0.1), items=(11,)), items=(11,))
        == []
    )


# -- the property: random lists per station, random poses, noise, chunking ---------------

CODES = sorted(ITEMS)
RESOLUTION = {"fixed2": 0.005, "fixed4": 0.00005, "extended": 5e-6}


def _tolerance(item, fmt, value) -> float:
    if item.kind == "b16":
        return item.full_scale / 8192 / (CM_PER_INCH if item.quantity == "position" else 1)
    if item.kind == "extended":
        return 5e-6 * abs(value) + 1e-99  # below 1e-99 the unit writes 0
    if fmt == "binary":
        return 1e-6 * max(abs(value), 1.0)
    return RESOLUTION[f"fixed{item.decimals}"] + 1e-9


poses = st.tuples(
    st.tuples(*[st.floats(-115, 115)] * 3),  # position, inches
    st.tuples(st.floats(-180, 180), st.floats(-89, 89), st.floats(-180, 180)),
    st.tuples(*[st.floats(-100, 100)] * 3),  # relative
    st.integers(0, 1),  # stylus
    st.sampled_from([chr(c) for c in STATUS_CHARS]),
)


def _clean(data: bytes) -> bytes:
    return re.sub(rb"0(?=[1-4])", b"o", data)


@st.composite
def cases(draw, fmt):
    lists = {}
    for s in (1, 2, 3, 4):
        items = tuple(draw(st.lists(st.sampled_from(CODES), min_size=1, max_size=6)))
        assume(list_error(items, fmt) is None)
        lists[s] = items
    parts, expected = [_clean(draw(st.binary(max_size=30)))], []
    for _ in range(draw(st.integers(1, 8))):
        s = draw(st.integers(1, 4))
        position, angles, relative, stylus, status = draw(poses)
        rec = encode_record(
            s,
            position,
            angles,
            format=fmt,
            items=lists[s],
            status=status,
            units="inches",
            relative=relative,
            stylus=stylus,
        )
        assume(not HEADER.search(rec, 1))
        if draw(st.booleans()):  # a truncated record of another station first
            o = draw(st.integers(1, 4))
            other = encode_record(
                o, position, angles, format=fmt, items=lists[o], units="inches", relative=relative
            )
            assume(len(other) > 4 and not HEADER.search(other, 1))
            parts.append(other[: draw(st.integers(1, len(other) - 1))])
        parts.append(rec)
        expected.append((rec, s, position, angles, relative, stylus))
        parts.append(_clean(draw(st.binary(max_size=30))))
    return lists, b"".join(parts), expected


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_property_any_lists_encode_then_parse(fmt):
    @settings(
        max_examples=40,  # each example parses a random stream under the run-time checks
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(data=st.data())
    def check(data):
        lists, stream, expected = data.draw(cases(fmt))
        cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
        parser = RecordParser(fmt, lists, units="inches")
        got = []
        for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
            got += parser.feed(stream[lo:hi])
        got += parser.flush()
        assert [r.raw for r in got] == [e[0] for e in expected]
        for r, (_, s, position, angles, relative, stylus) in zip(got, expected, strict=True):
            rot = attitude_matrix(*angles)
            truth = {
                "position": position,
                "relative": relative,
                "angles": angles,
                "quaternion": matrix_quaternion(rot),
                "xdircos": rot[0],
                "ydircos": rot[1],
                "zdircos": rot[2],
            }
            assert r.station == s
            seen = set()
            for code in lists[s]:
                item = ITEMS[code]
                q = item.quantity
                if q is None or q in seen:
                    continue
                seen.add(q)
                if q == "stylus":
                    assert r.stylus == stylus
                    continue
                value = np.asarray(getattr(r, q))
                want = np.asarray(truth[q], float)
                if q == "angles":  # compare attitudes: +-180 azimuth and roll are one
                    np.testing.assert_allclose(
                        attitude_matrix(*value),
                        rot,
                        atol=4 * np.deg2rad(_tolerance(item, fmt, 180)),
                    )
                    continue
                tol = [_tolerance(item, fmt, v) for v in want]
                assert np.all(np.abs(value - want) <= tol), (code, value, want)

    check()


# -- the emulator's configuration commands -------------------------------------------------


def _still(t):
    """A motion that does not move (boresight and increment tests)."""
    pos = np.array([[45.0, -20, 10], [-30.0, 18, -12], [50.0, 10, 5], [60.0, 0, 0]])
    ang = np.array([[0.0, 0, 0], [20.0, -30, 10], [-60.0, 40, 170], [5.0, 5, 5]])
    return pos, ang


def _ask(port, command: bytes) -> bytes:
    port.write(command)
    return port.read_until(b"\r\n")


def _poll(port, emu, n: int):
    port.reset_input_buffer()
    port.write(b"P")
    length = sum(record_length(emu.format, emu.items[s]) for s in (1, 2, 3, 4) if emu.active[s])
    data = port.read(length)
    return {r.station: r for r in parse_records(data, emu.format, emu.items, units=emu.units)}


def test_emulator_acts_on_units_hemisphere_alignment_boresight():
    with FastrakEmulator(motion=_still) as emu, serial.Serial(emu.port, timeout=0.5) as port:
        pos, ang = _still(0)
        port.write(b"u" + b"".join(f"O{s},2,11,1\r".encode() for s in (1, 2, 3, 4)))
        time.sleep(0.1)
        recs = _poll(port, emu, 4)
        # station 2 sits behind the transmitter: the forward hemisphere mirrors it
        np.testing.assert_allclose(recs[1].position, pos[0], atol=0.005)
        np.testing.assert_allclose(recs[2].position, -pos[1], atol=0.005)
        assert _ask(port, b"H2\r") == b"22H   1.00   0.00   0.00\r\n"
        port.write(b"H2,0,0,0\rH1,-1,0,0\rU")  # tracking for 2; the back for 1; inches
        time.sleep(0.1)
        recs = _poll(port, emu, 4)
        np.testing.assert_allclose(recs[2].position, pos[1] / CM_PER_INCH, atol=0.005)
        np.testing.assert_allclose(recs[1].position, -pos[0] / CM_PER_INCH, atol=0.005)
        # alignment: origin at station 3, x axis along the transmitter's y, y along -x
        o = pos[2] / CM_PER_INCH
        port.write(
            f"A3,{o[0]},{o[1]},{o[2]},{o[0]},{o[1] + 10},{o[2]},"
            f"{o[0] - 10},{o[1]},{o[2]}\r".encode()
        )
        # boresight station 4 with reference angles 10, 0, 0
        port.write(b"G4,10,0,0\rB4\r")
        time.sleep(0.1)
        recs = _poll(port, emu, 4)
        np.testing.assert_allclose(recs[3].position, 0.0, atol=0.005)
        m = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # the new axes as columns
        np.testing.assert_allclose(
            quaternion_matrix(recs[3].quaternion), m.T @ attitude_matrix(*ang[2]), atol=2e-4
        )
        np.testing.assert_allclose(
            quaternion_matrix(recs[4].quaternion), attitude_matrix(10, 0, 0), atol=2e-4
        )
        assert _ask(port, b"G4\r") == b"24G  10.00   0.00   0.00\r\n"
        port.write(b"R3\rb4\r")
        time.sleep(0.1)
        recs = _poll(port, emu, 4)
        np.testing.assert_allclose(recs[3].position, pos[2] / CM_PER_INCH, atol=0.005)
        np.testing.assert_allclose(
            quaternion_matrix(recs[4].quaternion), attitude_matrix(*ang[3]), atol=2e-4
        )
        # refused: a collinear alignment, an unknown item, a list over 254 bytes, a
        # filter out of range; the settings stay
        for bad in (
            b"A1,0,0,0,1,0,0,2,0,0\r",
            b"O1,2,9\r",
            b"O1," + b"61," * 4 + b"61\r",
            b"x2,0.2,0.8,0.8\r",
        ):
            assert _ask(port, bad).startswith(b"2 E*ERROR*"), bad
        assert _ask(port, b"O1\r") == b"21O 211 1\r\n"
        assert _ask(port, b"x\r") == b"2 x  0.200  0.200  0.800  0.950\r\n"
        port.write(b"x0.2,0.2,0.8,0.8\rv4\r")
        assert _ask(port, b"x\r") == b"2 x  0.200  0.200  0.800  0.800\r\n"
        assert b"*ERROR*" not in port.read(200)


def test_every_item_through_the_emulator_matches_what_it_sent():
    lists = {
        1: (2, 3, 4, 5, 6, 7, 11, 16, 1),
        2: (18, 19, 20, 0, 1),
        3: (52, 54, 55, 56, 57, 51),
        4: (61, 53, 4, 2, 0),
    }
    with FastrakEmulator(motion=_still) as emu, serial.Serial(emu.port, timeout=0.5) as port:
        port.write(b"".join(f"O{s},{','.join(map(str, v))}\r".encode() for s, v in lists.items()))
        for fmt in (b"F", b"f"):
            port.write(fmt)
            time.sleep(0.1)
            before = len(emu.sent)
            recs = _poll(port, emu, 4)
            sent = {r.station: r for r in emu.sent[before:]}
            assert sorted(recs) == [1, 2, 3, 4]
            for s, r in recs.items():
                assert r.raw == sent[s].data
                truth = sent[s]
                np.testing.assert_allclose(r.position, truth.position, atol=0.04)
                np.testing.assert_allclose(
                    r.quaternion
                    if r.quaternion is not None
                    else matrix_quaternion(attitude_matrix(*r.angles)),
                    truth.quaternion,
                    atol=3e-4,
                )
            assert recs[1].stylus == 0 and recs[1].relative is not None
            assert recs[1].xdircos is not None and recs[3].zdircos is not None
            assert recs[4].quaternion is not None and recs[4].relative is not None
        assert b"*ERROR*" not in emu.sent_bytes


def test_increment_skips_a_station_that_did_not_move():
    with FastrakEmulator(motion=_still) as emu, serial.Serial(emu.port, timeout=0.5) as port:
        port.write(b"I1,1\r")
        time.sleep(0.1)
        first = _poll(port, emu, 4)
        port.write(b"P")
        second = parse_records(port.read(3 * 47), items=(2, 4, 1))
    assert sorted(first) == [1, 2, 3, 4] and [r.station for r in second] == [2, 3, 4]


# -- orientation whichever item carried it -------------------------------------------------


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_load_recording_rotations_whichever_item(tmp_path, fmt):
    rng = np.random.default_rng(5)
    t = 40
    pos = rng.uniform(-100, 100, (t, 4, 3))
    ang = rng.uniform([-179, -85, -179], [179, 85, 179], (t, 4, 3))
    rot = attitude_matrix(ang[..., 0], ang[..., 1], ang[..., 2])
    lists = {1: (2, 4, 1), 2: (2, 11, 1), 3: (2, 5, 6, 7, 1), 4: (18, 20, 1)}
    tolerance = {1: 2e-4, 2: 2e-4, 3: 2e-4, 4: 1e-3}
    meta = recording_meta(
        port="hand",
        baud=115200,
        stations=(1, 2, 3, 4),
        items=lists,
        units="cm",
        format=fmt,
        status_record="",
        start_unix=0.0,
    )
    raw = b"".join(
        encode_record(
            s, pos[k, s - 1], ang[k, s - 1], format=fmt, items=lists[s], rotation=rot[k, s - 1]
        )
        for k in range(t)
        for s in (1, 2, 3, 4)
    )
    writer = RecordingWriter(tmp_path / "rec", meta)
    writer.append(0.5, raw)
    writer.close()
    rec = load_recording(tmp_path / "rec")
    assert rec.meta["output_items"] == {str(s): list(v) for s, v in lists.items()}
    assert rec.n_records == 4 * t and rec.skipped_bytes == 0
    p_cm, r = rec.poses()
    for s in (1, 2, 3, 4):
        np.testing.assert_allclose(r[:, s - 1], rot[:, s - 1], atol=tolerance[s])
        np.testing.assert_allclose(
            p_cm[:, s - 1], pos[:, s - 1], atol=0.04 if s == 4 else 0.005 + 1e-9
        )
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )  # orthonormal, even from four decimals
    np.testing.assert_allclose(attitude_matrix(*np.moveaxis(rec.angles, -1, 0)), rot, atol=1e-3)
    assert rec.values["position"].shape == (t, 4, 3)
    np.testing.assert_array_equal(rec.angles[:, 0], rec.values["angles"][:, 0])
    assert np.isnan(rec.values["angles"][:, 1]).all()  # station 2 recorded no angles
    np.testing.assert_allclose(rec.angles[:, 1], attitude_angles(r[:, 1]))
