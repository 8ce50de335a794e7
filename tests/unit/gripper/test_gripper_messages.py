"""Payload layouts of the gripper protocol."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harvestbot.drivers.gripper import messages as m

dist = st.one_of(st.none(), st.floats(0.0, 6000.0))


@given(st.integers(0, 2**32 - 1), dist, dist, dist)
def test_ir_round_trip_to_a_tenth_of_a_mm(t_us, a, b, c):
    got = m.unpack_ir(m.pack_ir(m.IrSample(t_us, (a, b, c))))
    assert got.t_us == t_us
    for x, y in zip(got.distances_mm, (a, b, c), strict=True):
        if y is None:
            assert x is None
        else:
            assert x == pytest.approx(y, abs=0.05 + 1e-9)


def test_status_flags():
    s = m.Status(True, False, True, 200, 3, 12345)
    assert m.unpack_status(m.pack_status(s)) == s


def test_cut_and_punnet_round_trip():
    c = m.CutResult(False, (7.5, None, 12.0))
    assert m.unpack_cut(m.pack_cut(c)) == c
    p = m.PunnetSample(True, (84.0, 86.5))
    assert m.unpack_punnet(m.pack_punnet(p)) == p


def test_wrong_lengths_are_payload_errors():
    with pytest.raises(m.PayloadError, match="IR payload has 3 bytes, expected 10"):
        m.unpack_ir(b"\x00\x01\x02")
    with pytest.raises(m.PayloadError, match="flag must be 0 or 1"):
        m.unpack_flag(b"\x02", "SET_FINGERS")
    with pytest.raises(m.PayloadError, match="reset cause 9"):
        m.unpack_boot(b"\x01\x09abc")


def test_reply_types_and_requests_are_disjoint():
    replies = {m.reply_type(r) for r in m.REQUESTS}
    assert not replies & {int(t) for t in m.MsgType}
    assert all(r < m.MsgType.ERROR for r in m.REQUESTS)
