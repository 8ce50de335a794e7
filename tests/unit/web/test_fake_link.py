"""The fake robot link reacts to commands as the controller will (stepped on a manual clock)."""

from __future__ import annotations

from harvestbot.core.types import ArmId
from harvestbot.state import Command, CommandKind, RunState, SceneView
from web.fake_link import TICK_HZ, FakeRobotLink
from web.fake_world import default_scene

DT = 1.0 / TICK_HZ


class Runner:
    def __init__(self, **kwargs):
        self.t = 0.0
        self.link = FakeRobotLink(clock=lambda: self.t, **kwargs)

    def send(self, kind, **kw):
        self.link.send(Command(kind, source="test", **kw))
        return self.link.step(self.t)

    def run(self, seconds):
        snap = self.link.snapshot()
        for _ in range(round(seconds / DT)):
            self.t += DT
            snap = self.link.step(self.t)
        return snap

    def run_until(self, predicate, max_s=60.0):
        for _ in range(round(max_s / DT)):
            self.t += DT
            snap = self.link.step(self.t)
            if predicate(snap):
                return snap
        raise AssertionError("condition not reached")


def test_idle_until_start_then_running_and_picking():
    r = Runner()
    snap = r.run(1.0)
    assert snap.run_state is RunState.IDLE and snap.counters.picked == 0
    r.send(CommandKind.START)
    snap = r.run_until(lambda s: s.run_state is RunState.RUNNING)
    snap = r.run_until(lambda s: any(a.target_key for a in s.arms))
    active = {t.key: t for t in snap.targets if t.state.value == "active"}
    for a in snap.arms:
        if a.target_key:
            t = active[a.target_key]
            assert len(t.blocks_top) == 6 and len(t.blocks_bottom) == 6 and len(t.path_mm) >= 2
    snap = r.run_until(lambda s: s.counters.picked >= 3)
    assert all(0.0 <= a.position_mm[2] <= 500.0 for a in snap.arms)
    assert snap.counters.seconds_per_berry
    assert snap.cycle_times and snap.cycle_times[-1][2] > 0
    assert any(b.state == "picked" for b in r.link.scene().berries)
    assert r.link.frame() is not None and len(r.link.frame().points_mm) > 0


def test_emergency_stop_halts_every_axis_at_once():
    r = Runner()
    r.send(CommandKind.START)
    r.run_until(
        lambda s: s.run_state is RunState.RUNNING and any(a.speed_mm_s > 50 for a in s.arms)
    )
    snap = r.send(CommandKind.EMERGENCY_STOP)  # same instant: handled before the world moves on
    assert snap.run_state is RunState.ESTOPPED
    assert all(a.speed_mm_s == 0.0 for a in snap.arms)
    held = [a.position_mm for a in snap.arms]
    picked = snap.counters.picked
    snap = r.run(2.0)
    assert [a.position_mm for a in snap.arms] == held and snap.counters.picked == picked
    # Nothing but a reset gets it going again.
    r.send(CommandKind.START)
    assert r.run(0.5).run_state is RunState.ESTOPPED
    r.send(CommandKind.RESET)
    assert r.link.snapshot().run_state is RunState.IDLE
    assert all(v == "normal" for v in r.link.snapshot().devices.values())


def test_pause_holds_and_continue_resumes():
    r = Runner()
    r.send(CommandKind.START)
    r.run_until(
        lambda s: s.run_state is RunState.RUNNING and any(a.speed_mm_s > 50 for a in s.arms)
    )
    snap = r.send(CommandKind.PAUSE)
    assert snap.run_state is RunState.PAUSED and all(a.speed_mm_s == 0 for a in snap.arms)
    picked = snap.counters.picked
    assert r.run(1.0).counters.picked == picked
    r.send(CommandKind.CONTINUE)
    r.run_until(lambda s: s.counters.picked > picked)


def test_stop_parks_the_arms():
    r = Runner()
    r.send(CommandKind.START)
    r.run_until(lambda s: s.counters.picked >= 1)
    r.send(CommandKind.STOP)
    snap = r.run_until(lambda s: s.run_state is RunState.STOPPED)
    assert snap.arms[0].position_mm == (0.0, 0.0, 0.0)
    assert snap.arms[1].position_mm[1:] == (0.0, 0.0)


def test_one_arm_mode_parks_arm2():
    r = Runner()
    r.send(CommandKind.SET_ARMS, arms=1)
    r.send(CommandKind.START)
    snap = r.run_until(lambda s: s.counters.picked >= 2)
    assert snap.arms_mode == 1
    arm2 = snap.arms[1]
    assert arm2.picked == 0 and arm2.activity in ("park", "home")


def test_manual_jog_and_rail_guard():
    r = Runner()
    r.send(CommandKind.MANUAL, on=True)
    assert r.link.snapshot().run_state is RunState.MANUAL
    r.send(CommandKind.JOG, arm=ArmId.ARM1, delta_mm=(50.0, 20.0, 10.0))
    snap = r.run(2.0)
    assert snap.arms[0].position_mm == (50.0, 20.0, 10.0)
    # Arm 2 would come within the safety distance of arm 1: refused, with a warning.
    r.send(CommandKind.JOG, arm=ArmId.ARM2, delta_mm=(-900.0, 0.0, 0.0))
    snap = r.run(2.0)
    assert snap.arms[1].position_mm[0] == 1200.0
    assert "rail gap" in snap.events[-1].message and not snap.rail_violation


def test_drive_one_edge_in_manual_mode():
    r = Runner()
    start = r.link.snapshot().base_node
    r.send(CommandKind.DRIVE_EDGE, node="r1_3")  # not in manual mode: refused
    assert r.link.snapshot().base_node == start
    r.send(CommandKind.MANUAL, on=True)
    r.send(CommandKind.DRIVE_EDGE, node="r2_1")  # not adjacent: refused
    r.send(CommandKind.DRIVE_EDGE, node="r1_2")
    snap = r.run(2.0)
    assert snap.base_node == "r1_2" and snap.base_pose[0] > 0


def test_fault_and_reset_of_one_device():
    r = Runner()
    r.send(CommandKind.START)
    r.run_until(lambda s: s.run_state is RunState.RUNNING)
    r.link.inject_fault("gripper2", "no serial reply")
    snap = r.link.snapshot()
    assert snap.run_state is RunState.FAULTED and snap.devices["gripper2"].startswith("faulted")
    r.send(CommandKind.RESET, device="gripper2")
    snap = r.link.snapshot()
    assert snap.run_state is RunState.IDLE and snap.devices["gripper2"] == "normal"


def test_load_scene_through_the_loader_bumps_the_version():
    loaded: list[str] = []

    def loader(path: str) -> SceneView:
        loaded.append(path)
        return default_scene(seed=9)

    r = Runner(scene_loader=loader)
    v = r.link.scene().version
    r.send(CommandKind.LOAD_SCENE, path="x.yaml")
    assert loaded == ["x.yaml"] and r.link.scene().version > v


def test_thread_mode_runs_on_its_own():
    import time

    link = FakeRobotLink()
    with link:
        link.send(Command(CommandKind.EMERGENCY_STOP))
        deadline = time.monotonic() + 2.0
        while link.snapshot().run_state is not RunState.ESTOPPED and time.monotonic() < deadline:
            time.sleep(0.005)
    assert link.snapshot().run_state is RunState.ESTOPPED
