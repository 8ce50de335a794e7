"""The emulated drive on its own (no bus): frames in, frames out, a hand-driven clock.

Its state machine is checked against canopen's CiA 402 transition table, its motion against the
shared motion model, and its homing, halt, quick stop and faults against what CiA 402 specifies.
"""

from __future__ import annotations

import random

import pytest
from canopen.profiles.p402 import State402

from harvestbot.drivers.can import codec, od
from harvestbot.drivers.can.codec import Cia402State as S
from harvestbot.drivers.can.codec import Cw
from harvestbot.planning.motion import Trapezoid
from harvestbot.sim.can_emulator.drive import (
    EMCY_FOLLOWING_ERROR,
    EMCY_MOTOR_BLOCKED,
    DriveEmulator,
    DriveParams,
)

NODE = 3
CPM = 100.0


class Drive:
    """A drive plus what it sent."""

    def __init__(self, initial_mm: float = 50.0, **params) -> None:
        self.sent: list[codec.Frame] = []
        p = DriveParams(
            NODE,
            "arm1.z",
            CPM,
            1,
            switch_mm=-1.0,
            travel_min_mm=0.0,
            travel_max_mm=500.0,
            initial_mm=initial_mm,
            **params,
        )
        self.d = DriveEmulator(p, 127, self.sent.append, random.Random(1))
        self.now = 0.0
        self.d.boot(0.0)
        for index, sub, data in od.pdo_mapping_writes(NODE):
            self.sdo_write(index, sub, data)
        self.d.handle(codec.encode_nmt(codec.NmtCommand.START, 0), self.now)

    def sdo_write(self, index, sub, data):
        self.d.handle(codec.encode_sdo_download(NODE, index, sub, data), self.now)
        answer = codec.decode_sdo_response(self.sent[-1])
        assert answer.kind == codec.SdoKind.DOWNLOAD, codec.sdo_abort_text(answer.abort_code)

    def write(self, entry, value):
        self.sdo_write(*od.write_for(entry, value))

    def cw(self, controlword, mode=1):
        self.d.handle(codec.encode_rpdo1(NODE, controlword, mode), self.now)

    def target(self, counts, velocity):
        self.d.handle(codec.encode_rpdo2(NODE, counts, velocity), self.now)

    def at(self, t):
        self.now = t
        self.d.update(t)
        return self

    def enable(self):
        for cw in (0x06, 0x07, 0x0F):
            self.cw(cw)
        assert self.d.state == S.OPERATION_ENABLED

    def emcys(self):
        return [codec.decode_emcy(f).error_code for f in self.sent if f.function == 0x080]


_BY_NAME = {s.name.replace("_", " "): s for s in S}


def _put_in(drive: Drive, state: S) -> None:
    d = drive.d
    if state == S.FAULT:
        d.fault(0x1000, drive.now)
        return
    path = {
        S.SWITCH_ON_DISABLED: [],
        S.READY_TO_SWITCH_ON: [0x06],
        S.SWITCHED_ON: [0x06, 0x07],
        S.OPERATION_ENABLED: [0x06, 0x07, 0x0F],
        S.QUICK_STOP_ACTIVE: [0x06, 0x07, 0x0F],
    }[state]
    for cw in path:
        drive.cw(cw)
    if state == S.QUICK_STOP_ACTIVE:
        drive.target(30_000, 20_000)
        drive.cw(0x0F | Cw.NEW_SET_POINT)
        drive.at(0.5)
        drive.cw(0x02)
    assert d.state == state


@pytest.mark.parametrize(("pair", "controlword"), sorted(State402.TRANSITIONTABLE.items()))
def test_state_machine_follows_the_cia402_transition_table(pair, controlword):
    source, target = pair
    if source in ("START", "NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE"):
        pytest.skip("automatic transitions (power-up, end of fault reaction)")
    if pair == ("QUICK STOP ACTIVE", "OPERATION ENABLED"):
        pytest.skip("transition 16 exists only with quick stop options 5-8; ours is 2")
    drive = Drive()
    _put_in(drive, _BY_NAME[source])
    drive.cw(controlword)
    assert drive.d.state == _BY_NAME[target]


def test_power_up_mapping_is_not_ours_and_ours_is_installed():
    sent: list[codec.Frame] = []
    p = DriveParams(NODE, "z", CPM, 1, -1.0, 0.0, 500.0, 10.0)
    d = DriveEmulator(p, 127, sent.append, random.Random(1))
    d.boot(0.0)
    assert sent[-1] == codec.Frame(0x703, b"\x00")  # boot-up
    d.handle(codec.encode_nmt(codec.NmtCommand.START, NODE), 0.0)
    d.handle(codec.encode_sync(), 0.0)
    assert sent[-1] == codec.Frame(0x703, b"\x00")  # default TPDO1 is event-driven: no answer
    drive = Drive()
    drive.d.handle(codec.encode_sync(), 0.0)
    assert [f.cob_id for f in drive.sent[-2:]] == [0x183, 0x283]
    assert len(drive.sent[-2].data) == 7


def test_mapping_changes_need_an_invalid_pdo():
    drive = Drive()
    drive.d.handle(codec.encode_sdo_download(NODE, 0x1A00, 1, b"\x10\x00\x41\x60"), 0.0)
    answer = codec.decode_sdo_response(drive.sent[-1])
    assert answer.kind == codec.SdoKind.ABORT and answer.abort_code == 0x06010000


def test_profile_position_follows_the_shared_trapezoid_with_the_handshake():
    drive = Drive()
    drive.write(od.PROFILE_ACCELERATION, 200_000)
    drive.enable()
    drive.target(40_000, 50_000)
    drive.cw(0x0F | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
    sw = drive.d.statusword()
    assert sw & codec.Sw.SET_POINT_ACK and not sw & codec.Sw.TARGET_REACHED
    drive.cw(0x0F)
    assert not drive.d.statusword() & codec.Sw.SET_POINT_ACK
    expected = Trapezoid.plan(0.0, 40_000.0, 50_000.0, 200_000.0)
    for t in (0.1, 0.4, 0.7):
        assert drive.at(t).d.actual == pytest.approx(expected.position(t), abs=1.0)
    drive.at(expected.duration + 0.01)
    assert drive.d.statusword() & codec.Sw.TARGET_REACHED
    assert drive.d.velocity == 0


def test_halt_stops_on_the_quick_stop_ramp_and_continue_resumes():
    drive = Drive()
    drive.write(od.QUICK_STOP_DECELERATION, 3_000_000)  # 30 000 mm/s^2
    drive.write(od.HALT_OPTION, 2)
    drive.enable()
    drive.target(60_000, 60_000)
    drive.cw(0x0F | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
    drive.cw(0x0F)
    drive.at(0.5)
    drive.cw(0x0F | Cw.HALT)
    assert drive.d.stop_done_s - drive.d.stop_requested_s <= 0.0205  # 600 mm/s in 20 ms
    held = drive.at(0.6).d.actual
    assert drive.at(0.9).d.actual == held
    assert drive.d.statusword() & codec.Sw.TARGET_REACHED  # halted: velocity 0
    drive.cw(0x0F)
    drive.at(5.0)
    assert drive.d.actual == pytest.approx(60_000)


def test_quick_stop_ramps_down_then_switch_on_disabled():
    drive = Drive()
    drive.enable()
    drive.target(60_000, 60_000)
    drive.cw(0x0F | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
    drive.at(0.5)
    drive.cw(0x02)
    assert drive.d.state == S.QUICK_STOP_ACTIVE
    drive.at(0.6)
    assert drive.d.state == S.SWITCH_ON_DISABLED


def test_homing_to_the_switch_sets_the_home_offset():
    drive = Drive(initial_mm=40.0)
    drive.write(od.HOME_OFFSET, -100)
    drive.enable()
    drive.cw(0x0F, mode=6)
    drive.cw(0x0F | Cw.NEW_SET_POINT, mode=6)
    drive.at(0.5)
    assert not drive.d.homing_attained
    drive.at(3.0)
    sw = drive.d.statusword()
    assert sw & codec.Sw.SET_POINT_ACK and sw & codec.Sw.TARGET_REACHED
    assert drive.d.actual == -100
    assert drive.d.physical_mm == pytest.approx(-1.0, abs=1e-6)


def test_a_blocked_axis_is_a_stall_and_a_weak_one_a_following_error():
    drive = Drive()
    drive.write(od.FOLLOWING_ERROR_WINDOW, 500)
    drive.enable()
    drive.target(40_000, 40_000)
    drive.cw(0x0F | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
    drive.at(0.2)
    drive.d.blocked = True
    for k in range(1, 20):
        drive.at(0.2 + 0.01 * k)
    assert drive.d.state in (S.FAULT, S.FAULT_REACTION_ACTIVE)
    assert drive.emcys()[-1] == EMCY_MOTOR_BLOCKED
    weak = Drive(max_speed_mm_s=100.0)
    weak.write(od.FOLLOWING_ERROR_WINDOW, 500)
    weak.enable()
    weak.target(40_000, 40_000)
    weak.cw(0x0F | Cw.NEW_SET_POINT | Cw.CHANGE_IMMEDIATELY)
    for k in range(1, 60):
        weak.at(0.01 * k)
    assert weak.emcys()[-1] == EMCY_FOLLOWING_ERROR
    assert weak.d.statusword() & codec.Sw.FOLLOWING_ERROR
    weak.cw(0x00)
    weak.cw(0x80)  # fault reset: EMCY error reset (code 0) and switch-on disabled
    assert weak.d.state == S.SWITCH_ON_DISABLED and weak.emcys()[-1] == 0


def test_sdo_server_refusals():
    drive = Drive()
    cases = [
        (codec.encode_sdo_download(NODE, 0x6041, 0, b"\x00\x00"), 0x06010002),
        (codec.encode_sdo_download(NODE, 0x6040, 0, b"\x00"), 0x06070010),
        (codec.encode_sdo_upload(NODE, 0x6099, 9), 0x06090011),
        (codec.encode_sdo_upload(NODE, 0x2100, 0), 0x06020000),
    ]
    for request, code in cases:
        drive.d.handle(request, 0.0)
        assert codec.decode_sdo_response(drive.sent[-1]).abort_code == code
