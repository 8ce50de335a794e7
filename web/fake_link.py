"""FakeRobotLink: a RobotLink that behaves like the controller will, without any device.

It exists so the console can be developed, demonstrated and tested before (and beside) the real
controller. Like the controller it owns its state in one thread and takes Commands from a queue:
``send`` only enqueues and wakes that thread. It models what the console shows: two arms on one
rail moving with the shared trapezoid model (``harvestbot.planning.motion``), picking the ripe
berries of the current image area, failing where a mechanism says so (a berry wider than the
gripper mouth never fits; a berry with three or more occupied top blocks needs a second attempt),
filling punnets, then driving the base to the next image area of the tour.

What it does not model: vision (it reads the scene's truth), physics, CAN or serial timing.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.planning.motion import CartesianMove, plan_move
from harvestbot.state import (
    ArmView,
    BerryView,
    Command,
    CommandKind,
    Counters,
    Event,
    EventLevel,
    FrameView,
    RunState,
    SceneView,
    Snapshot,
    TargetState,
    TargetView,
)
from web.fake_world import RIPE_THRESHOLD, default_scene, render_frame
from web.geometry import BLOCK_ORDER, block_bounds, inside

#: The controller's status rate (the arms report at 40 Hz).
TICK_HZ = 40.0
#: Camera frames a few times a second, as the real pipeline delivers them.
FRAME_PERIOD_S = 0.2
#: Gripper mouth (paper: 45 mm): a wider berry never fits.
MOUTH_MM = 45.0
#: Cut and swallow, and the drop into the punnet (s).
CUT_S = 0.4
DROP_S = 0.25
#: Homing at start and driving one map edge (s).
HOMING_S = 0.6
DRIVE_EDGE_S = 1.5
#: Berries per punnet before it counts as full.
PUNNET_CAPACITY = 12
#: Events kept for the snapshot's tail.
EVENT_TAIL = 30
#: Cycle times kept for the console's plot.
CYCLE_TAIL = 200
#: How long ``stop`` waits for the thread to finish its tick (s).
THREAD_JOIN_TIMEOUT_S = 2.0


@dataclass
class _Arm:
    arm: ArmId
    x_range_mm: tuple[float, float]
    home_x_mm: float
    position: Vec3
    move: CartesianMove | None = None
    move_start_s: float = 0.0
    waypoints: list[tuple[str, Vec3]] = field(default_factory=list)
    activity: str = "idle"
    dwell_until_s: float | None = None
    target: str | None = None
    target_start_s: float = 0.0
    queue: list[str] = field(default_factory=list)
    punnet_count: int = 0
    picked: int = 0
    cycles: list[float] = field(default_factory=list)
    fault: str | None = None
    on_waypoint: bool = False

    def speed(self, now_s: float) -> float:
        if self.move is None:
            return 0.0
        return self.move.speed(now_s - self.move_start_s)

    def where(self, now_s: float) -> Vec3:
        if self.move is None:
            return self.position
        return self.move.position(min(now_s - self.move_start_s, self.move.duration))


class FakeRobotLink:
    """A plausible, reactive stand-in for the controller behind the ``RobotLink`` seam.

    Thread-safe: ``snapshot``/``scene``/``frame`` return immutable objects, ``send`` enqueues.
    Drive it either with ``start()`` (a 40 Hz thread on ``time.monotonic``) or by calling
    ``step(now_s)`` yourself (tests, with any time base).
    """

    def __init__(
        self,
        scene: SceneView | None = None,
        *,
        scene_loader: Callable[[str], SceneView] | None = None,
        seed: int = 1,
        arm_x_ranges_mm: tuple[tuple[float, float], tuple[float, float]] = (
            (0.0, 900.0),
            (300.0, 1200.0),
        ),
        safety_distance_mm: float = 300.0,
        speed_mm_s: float = 700.0,
        accel_mm_s2: float = 4000.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._clock = clock
        self._seed = seed
        self._scene_loader = scene_loader
        self._safety_mm = safety_distance_mm
        self._speed = speed_mm_s
        self._accel = accel_mm_s2
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._wake = threading.Event()
        self._step_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        now = clock()
        self._t0 = now
        (x1lo, x1hi), (x2lo, x2hi) = arm_x_ranges_mm
        self._arms = {
            ArmId.ARM1: _Arm(ArmId.ARM1, (x1lo, x1hi), x1lo, Vec3(x1lo, 0.0, 0.0)),
            ArmId.ARM2: _Arm(ArmId.ARM2, (x2lo, x2hi), x2hi, Vec3(x2hi, 0.0, 0.0)),
        }
        self._state = RunState.IDLE
        self._message = "waiting for start"
        self._arms_mode = 2
        self._devices: dict[str, str] = {
            "arm1": "normal",
            "arm2": "normal",
            "gripper1": "normal",
            "gripper2": "normal",
            "camera": "normal",
            "punnet_station": "normal",
            "platform": "normal",
        }
        self._events: deque[Event] = deque(maxlen=EVENT_TAIL)
        self._cycles: deque[tuple[float, int, float]] = deque(maxlen=CYCLE_TAIL)
        self._picked = 0
        self._attempts = 0
        self._first_ok = 0
        self._two_ok = 0
        self._finished_targets = 0
        self._targets_seen = 0
        self._punnets = 0
        self._image_areas = 0
        self._area_berries: dict[str, BerryView] = {}
        self._target_states: dict[str, TargetState] = {}
        self._target_attempts: dict[str, int] = {}
        self._target_views: dict[str, TargetView] = {}
        self._phase_until_s: float | None = None
        self._scene = scene if scene is not None else default_scene(seed)
        self._tour = self._make_tour()
        self._base_node: str | None = self._tour[0] if self._tour else None
        self._base_pose = self._node_pose(self._base_node)
        self._drive: tuple[float, tuple[float, float, float], tuple[float, float, float]] | None
        self._drive = None
        self._drive_to: str | None = None
        self._frame: FrameView | None = None
        self._frame_id = 0
        self._next_frame_s = now
        self._snapshot = self._build_snapshot(now)
        self._log(now, EventLevel.INFO, "link", "fake robot link ready (no hardware)")

    # ---------------------------------------------------------------- RobotLink
    def snapshot(self) -> Snapshot:
        """The newest snapshot (never blocks)."""
        return self._snapshot

    def scene(self) -> SceneView:
        """The newest scene view (never blocks)."""
        return self._scene

    def frame(self) -> FrameView | None:
        """The newest camera frame, if any (never blocks)."""
        return self._frame

    def send(self, command: Command) -> None:
        """Queue ``command``; the link's thread (or the next ``step``) handles it."""
        self._commands.put(command)
        self._wake.set()

    # ---------------------------------------------------------------- running
    def start(self) -> None:
        """Run the 40 Hz loop in a daemon thread until ``stop``."""
        if self._thread is not None:
            return
        self._stopping.clear()
        self._thread = threading.Thread(target=self._run, name="fake-robot-link", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(THREAD_JOIN_TIMEOUT_S)
            self._thread = None

    def __enter__(self) -> FakeRobotLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        period = 1.0 / TICK_HZ
        next_tick = self._clock()
        while not self._stopping.is_set():
            # A command wakes the loop at once, as the controller's queue wakes its coordinator.
            self._wake.wait(max(0.0, next_tick - self._clock()))
            self._wake.clear()
            now = self._clock()
            self.step(now)
            if now >= next_tick:
                next_tick += period
                if next_tick < now:  # fell behind (e.g. a suspended laptop): skip, do not burst
                    next_tick = now + period

    def step(self, now_s: float | None = None) -> Snapshot:
        """Handle queued commands, advance the world to ``now_s`` and publish a snapshot."""
        with self._step_lock:
            now = self._clock() if now_s is None else now_s
            while True:
                try:
                    command = self._commands.get_nowait()
                except queue.Empty:
                    break
                self._handle(command, now)
            self._advance(now)
            if now >= self._next_frame_s:
                self._frame_id += 1
                self._frame = render_frame(self._scene, self._frame_id, now)
                self._next_frame_s = now + FRAME_PERIOD_S
            self._snapshot = self._build_snapshot(now)
            return self._snapshot

    def inject_fault(self, device: str, reason: str) -> None:
        """Make ``device`` fault with ``reason`` (for demos and tests): the run stops safely."""
        with self._step_lock:
            now = self._clock()
            self._devices[device] = f"faulted: {reason}"
            for arm in self._arms.values():
                if device in (arm.arm.label, f"gripper{int(arm.arm)}"):
                    arm.fault = reason
            self._halt_all(now)
            self._set_state(RunState.FAULTED, f"{device} faulted: {reason}", now)
            self._log(now, EventLevel.ERROR, device, f"fault: {reason}")
            self._snapshot = self._build_snapshot(now)

    # ---------------------------------------------------------------- commands
    def _handle(self, cmd: Command, now: float) -> None:
        k = cmd.kind
        s = self._state
        if k is CommandKind.EMERGENCY_STOP:
            self._halt_all(now)
            for arm in self._arms.values():
                self._devices[arm.arm.label] = "faulted: quick stop (emergency stop)"
            self._set_state(RunState.ESTOPPED, f"emergency stop from {cmd.source}", now)
            self._log(now, EventLevel.ERROR, cmd.source, "EMERGENCY STOP: every axis quick-stopped")
            return
        if s is RunState.ESTOPPED and k not in (CommandKind.RESET,):
            self._refuse(cmd, now, "emergency stop active: reset first")
            return
        if k is CommandKind.START and s in (RunState.IDLE, RunState.STOPPED, RunState.COMPLETED):
            if s is RunState.COMPLETED:
                self._tour = self._make_tour()
                self._base_node = self._tour[0] if self._tour else None
                self._base_pose = self._node_pose(self._base_node)
            self._set_state(RunState.STARTING, "homing arms, taking punnets", now)
            for arm in self._arms.values():
                self._release_target(arm)
                self._go(arm, Vec3(arm.home_x_mm, 0.0, 0.0), now, "home")
            self._phase_until_s = now + HOMING_S
        elif k is CommandKind.PAUSE and s is RunState.RUNNING:
            self._halt_all(now)
            self._set_state(RunState.PAUSED, f"paused by {cmd.source}", now)
        elif k is CommandKind.CONTINUE and s is RunState.PAUSED:
            for arm in self._arms.values():
                # A halted cut or drop starts over; moves resume from where the axes stopped.
                if arm.activity == "cut":
                    arm.dwell_until_s = now + CUT_S
                elif arm.activity == "punnet":
                    arm.dwell_until_s = now + DROP_S
                elif arm.activity == "to_punnet" and not arm.waypoints:
                    arm.waypoints = [("to_punnet", Vec3(arm.where(now).x, 40.0, 60.0))]
            self._set_state(RunState.RUNNING, "harvesting", now)
        elif k is CommandKind.STOP and s in (
            RunState.RUNNING,
            RunState.PAUSED,
            RunState.MANUAL,
            RunState.STARTING,
        ):
            self._set_state(RunState.STOPPING, "parking the arms", now)
            for arm in self._arms.values():
                arm.queue.clear()
                self._release_target(arm)
                arm.dwell_until_s = None
                self._park(arm, now)
        elif k is CommandKind.HOME and s in (RunState.IDLE, RunState.STOPPED, RunState.MANUAL):
            for arm in self._arms.values():
                self._go(arm, Vec3(arm.home_x_mm, 0.0, 0.0), now, "home")
            self._log(now, EventLevel.INFO, cmd.source, "homing both arms")
        elif k is CommandKind.RESET:
            self._reset(cmd, now)
        elif k is CommandKind.SET_ARMS and cmd.arms in (1, 2):
            self._arms_mode = int(cmd.arms)
            self._log(now, EventLevel.INFO, cmd.source, f"{self._arms_mode}-arm mode")
            if self._arms_mode == 1:
                arm2 = self._arms[ArmId.ARM2]
                self._arms[ArmId.ARM1].queue.extend(arm2.queue)
                arm2.queue.clear()
        elif k is CommandKind.MANUAL and cmd.on is not None:
            if cmd.on and s in (RunState.IDLE, RunState.STOPPED, RunState.PAUSED):
                self._halt_all(now)
                self._set_state(RunState.MANUAL, "manual: jog an arm or drive one edge", now)
            elif not cmd.on and s is RunState.MANUAL:
                self._set_state(RunState.IDLE, "waiting for start", now)
            else:
                self._refuse(cmd, now, f"not in {s.value}")
        elif k is CommandKind.JOG and s is RunState.MANUAL:
            self._jog(cmd, now)
        elif k is CommandKind.DRIVE_EDGE and s is RunState.MANUAL:
            self._drive_edge(cmd, now)
        elif k is CommandKind.LOAD_SCENE and s in (
            RunState.IDLE,
            RunState.STOPPED,
            RunState.COMPLETED,
        ):
            self._load_scene(cmd, now)
        else:
            self._refuse(cmd, now, f"not allowed while {s.value}")

    def _refuse(self, cmd: Command, now: float, why: str) -> None:
        self._log(now, EventLevel.WARNING, cmd.source, f"ignored {cmd.kind.value}: {why}")

    def _reset(self, cmd: Command, now: float) -> None:
        faulted = [d for d, v in self._devices.items() if v != "normal"]
        names = [cmd.device] if cmd.device else faulted
        for name in names:
            if name not in self._devices:
                self._refuse(cmd, now, f"no device {name!r}")
                return
            self._devices[name] = "normal"
            for arm in self._arms.values():
                if name in (arm.arm.label, f"gripper{int(arm.arm)}"):
                    arm.fault = None
            self._log(now, EventLevel.INFO, cmd.source, f"reset {name}")
        if self._state in (RunState.ESTOPPED, RunState.FAULTED) and all(
            v == "normal" for v in self._devices.values()
        ):
            self._set_state(RunState.IDLE, "reset: waiting for start", now)

    def _jog(self, cmd: Command, now: float) -> None:
        if cmd.arm is None or cmd.delta_mm is None:
            self._refuse(cmd, now, "jog needs an arm and a delta")
            return
        arm = self._arms[ArmId(cmd.arm)]
        p = arm.where(now)
        dx, dy, dz = cmd.delta_mm
        goal = Vec3(
            min(max(p.x + dx, arm.x_range_mm[0]), arm.x_range_mm[1]),
            min(max(p.y + dy, 0.0), 500.0),
            min(max(p.z + dz, 0.0), 500.0),
        )
        other = self._arms[ArmId.ARM2 if arm.arm is ArmId.ARM1 else ArmId.ARM1]
        gap = abs(goal.x - other.where(now).x)
        if gap < self._safety_mm:
            self._refuse(cmd, now, f"the rail gap would be {gap:.0f} mm < {self._safety_mm:.0f}")
            return
        self._go(arm, goal, now, "jog")

    def _drive_edge(self, cmd: Command, now: float) -> None:
        edges = {(a, b) for a, b, _ in self._scene.map.edges}
        if self._drive is not None or (self._base_node, cmd.node) not in edges:
            self._refuse(cmd, now, f"no edge {self._base_node} -> {cmd.node}")
            return
        assert cmd.node is not None
        self._start_drive(cmd.node, now)

    def _load_scene(self, cmd: Command, now: float) -> None:
        if self._scene_loader is None or cmd.path is None:
            self._refuse(cmd, now, "no scene loader")
            return
        try:
            scene = self._scene_loader(cmd.path)
        except Exception as e:  # a bad file must not kill the link's thread
            self._log(now, EventLevel.ERROR, cmd.source, f"cannot load {cmd.path}: {e}")
            return
        self._scene = replace(scene, version=self._scene.version + 1)
        self._target_states.clear()
        self._target_attempts.clear()
        self._target_views.clear()
        self._log(now, EventLevel.INFO, cmd.source, f"loaded scene {cmd.path}")

    # ---------------------------------------------------------------- world
    def _advance(self, now: float) -> None:
        for arm in self._arms.values():
            if arm.move is not None and now - arm.move_start_s >= arm.move.duration:
                arm.position = arm.where(now)
                arm.move = None
                if arm.on_waypoint and arm.waypoints:
                    arm.waypoints.pop(0)
        if self._drive is not None:
            self._advance_drive(now)
        s = self._state
        if s is RunState.STARTING and self._phase_until_s is not None:
            if now >= self._phase_until_s:
                self._phase_until_s = None
                self._set_state(RunState.RUNNING, "harvesting", now)
                self._assign_targets(now)
        elif s is RunState.RUNNING:
            for arm in self._arms.values():
                self._run_arm(arm, now)
            self._maybe_next_area(now)
        elif s is RunState.STOPPING and all(a.move is None for a in self._arms.values()):
            self._set_state(RunState.STOPPED, "stopped: arms parked", now)

    def _run_arm(self, arm: _Arm, now: float) -> None:
        if arm.fault is not None or arm.move is not None:
            return
        if arm.dwell_until_s is not None:
            if now < arm.dwell_until_s:
                return
            arm.dwell_until_s = None
            if arm.activity == "cut":
                self._finish_attempt(arm, now)
            elif arm.activity == "punnet":
                arm.activity = "idle"
        if arm.waypoints:
            label, goal = arm.waypoints[0]
            if self._rail_blocked(arm, goal.x, now):
                arm.activity = "wait"
                self._yield_if_deadlocked(arm, now)
                return
            self._go(arm, goal, now, label)
            return
        if arm.activity in ("approach", "push", "lift"):
            arm.activity = "cut"
            arm.dwell_until_s = now + CUT_S
            return
        if arm.activity == "to_punnet":
            arm.activity = "punnet"
            arm.dwell_until_s = now + DROP_S
            return
        if self._arms_mode == 1 and arm.arm is ArmId.ARM2:
            if arm.activity != "park":
                self._park(arm, now)
            return
        self._next_target(arm, now)

    def _rail_blocked(self, arm: _Arm, goal_x: float, now: float) -> bool:
        """Whether moving ``arm`` to ``goal_x`` would bring the carriages closer than the safety
        distance, counting the other arm's current position and where it is going."""
        other = self._other(arm)
        xs = [other.where(now).x] + ([other.move.x.end] if other.move is not None else [])
        if arm.arm is ArmId.ARM1:
            return min(xs) - goal_x < self._safety_mm
        return goal_x - max(xs) < self._safety_mm

    def _other(self, arm: _Arm) -> _Arm:
        return self._arms[ArmId.ARM2 if arm.arm is ArmId.ARM1 else ArmId.ARM1]

    def _yield_if_deadlocked(self, arm: _Arm, now: float) -> None:
        """Both arms waiting for each other: the secondary arm (2) backs off to the right."""
        arm1, arm2 = self._arms[ArmId.ARM1], self._arms[ArmId.ARM2]
        if not (arm1.activity == "wait" and arm2.activity == "wait" and arm2.move is None):
            return
        wanted = arm1.waypoints[0][1].x if arm1.waypoints else arm1.where(now).x
        back_x = min(arm2.x_range_mm[1], wanted + self._safety_mm + 1.0)
        p = arm2.where(now)
        if back_x > p.x:
            self._go(arm2, Vec3(back_x, p.y, p.z), now, "wait", on_waypoint=False)

    def _next_target(self, arm: _Arm, now: float) -> None:
        while arm.queue:
            key = arm.queue.pop(0)
            if self._target_states.get(key) not in (TargetState.PENDING, TargetState.RETRY):
                continue
            lo, hi = arm.x_range_mm
            if not lo <= self._target_views[key].position_mm[0] <= hi:
                self._target_states[key] = TargetState.SKIPPED  # out of this arm's stroke
                self._refresh_target(key)
                continue
            self._begin(arm, key, now)
            return
        if arm.activity not in ("park", "idle_parked"):
            self._park(arm, now)
            arm.activity = "park"

    def _begin(self, arm: _Arm, key: str, now: float) -> None:
        view = self._target_views[key]
        arm.target = key
        arm.target_start_s = now
        self._target_states[key] = TargetState.ACTIVE
        self._attempts += 1
        self._target_attempts[key] = self._target_attempts.get(key, 0) + 1
        self._target_views[key] = replace(
            view, state=TargetState.ACTIVE, attempts=self._target_attempts[key]
        )
        arm.waypoints = [
            ("approach" if i == 0 else "push" if i < len(view.path_mm) - 1 else "lift", Vec3(*p))
            for i, p in enumerate(view.path_mm)
        ]

    def _finish_attempt(self, arm: _Arm, now: float) -> None:
        key = arm.target
        assert key is not None
        view = self._target_views[key]
        attempts = self._target_attempts[key]
        crowded = sum(view.blocks_top) >= 3
        fits = view.diameter_mm <= MOUTH_MM
        if fits and not (crowded and attempts == 1):
            self._target_states[key] = TargetState.PICKED
            self._picked += 1
            arm.picked += 1
            arm.punnet_count += 1
            self._finished_targets += 1
            self._first_ok += attempts == 1
            self._two_ok += 1
            cycle = now - arm.target_start_s
            self._cycles.append((now - self._t0, int(arm.arm), round(cycle, 3)))
            arm.cycles.append(cycle)
            self._log(now, EventLevel.INFO, arm.arm.label, f"picked {key} ({cycle:.1f} s)")
            if arm.punnet_count >= PUNNET_CAPACITY:
                arm.punnet_count = 0
                self._punnets += 1
                self._log(now, EventLevel.INFO, "punnet_station", f"{arm.arm.label} punnet full")
        elif attempts == 1:
            self._target_states[key] = TargetState.RETRY
            arm.queue.insert(0, key)
            why = "too big for the mouth" if not fits else "neighbours in the way"
            self._log(now, EventLevel.WARNING, arm.arm.label, f"missed {key}: {why}, retrying")
        else:
            self._target_states[key] = TargetState.FAILED
            self._finished_targets += 1
            why = "too big for the mouth" if not fits else "neighbours in the way"
            self._log(now, EventLevel.WARNING, arm.arm.label, f"failed {key}: {why}")
        self._refresh_target(key)
        arm.target = None
        punnet = Vec3(arm.where(now).x, 40.0, 60.0)
        arm.waypoints = [("to_punnet", punnet)]
        self._go(arm, punnet, now, "to_punnet")

    def _assign_targets(self, now: float) -> None:
        """Split the ripe berries of the image area between the arms (left half to arm 1)."""
        ripe = [b for b in self._scene.berries if b.ripeness >= RIPE_THRESHOLD]
        all_pos = [b.position_mm for b in self._scene.berries]
        for arm in self._arms.values():
            arm.queue.clear()
        split = (self._arms[ArmId.ARM1].x_range_mm[1] + self._arms[ArmId.ARM2].x_range_mm[0]) / 2
        for b in sorted(ripe, key=lambda b: b.position_mm[0]):
            key = b.berry_id
            known = self._target_states.get(key)
            if known is TargetState.ACTIVE:
                known = self._target_states[key] = TargetState.PENDING
            if known in (TargetState.PENDING, TargetState.RETRY):
                who = self._target_views[key].arm or ArmId.ARM1
                self._arms[ArmId.ARM1 if self._arms_mode == 1 else who].queue.append(key)
                continue
            if known is not None:
                continue
            self._targets_seen += 1
            view = self._make_target(b, all_pos)
            x, y, z = b.position_mm
            reachable = 0.0 <= y <= 500.0 and 0.0 <= z <= 500.0
            self._target_views[key] = view
            if not reachable:
                self._target_states[key] = TargetState.SKIPPED
                self._refresh_target(key)
                continue
            self._target_states[key] = TargetState.PENDING
            who = ArmId.ARM1 if (self._arms_mode == 1 or x < split) else ArmId.ARM2
            self._target_views[key] = replace(view, arm=who)
            self._arms[who].queue.append(key)
        self._arms[ArmId.ARM2].queue.reverse()  # arm 2 works from the right end inwards
        self._log(now, EventLevel.INFO, "coordinator", f"image area: {len(ripe)} targets")

    def _make_target(self, b: BerryView, all_pos: list[tuple[float, float, float]]) -> TargetView:
        bounds = block_bounds(b.position_mm, b.diameter_mm, b.diameter_mm)
        others = [p for p in all_pos if p != b.position_mm]
        top = tuple(any(inside(p, bounds[("top", n)]) for p in others) for n in BLOCK_ORDER)
        bottom = tuple(any(inside(p, bounds[("bottom", n)]) for p in others) for n in BLOCK_ORDER)
        x, y, z = b.position_mm
        # Push towards the freer side: away from occupied left (LF, LR) or right (RF, RR) blocks.
        left = top[0] + top[1] + bottom[0] + bottom[1]
        right = top[4] + top[5] + bottom[4] + bottom[5]
        push = 0.0 if left == right else (25.0 if left > right else -25.0)
        path = (
            (x, y - 120.0, z - 110.0),
            (x + push, y - 40.0, z - 70.0),
            (x + push / 2, y - 10.0, z - 30.0),
            (x, y, z - 5.0),
            (x, y, z + 15.0),
        )
        return TargetView(
            key=b.berry_id,
            arm=None,
            position_mm=b.position_mm,
            diameter_mm=b.diameter_mm,
            state=TargetState.PENDING,
            blocks_top=top,
            blocks_bottom=bottom,
            path_mm=path,
        )

    def _refresh_target(self, key: str) -> None:
        st = self._target_states[key]
        self._target_views[key] = replace(
            self._target_views[key], state=st, attempts=self._target_attempts.get(key, 0)
        )
        berry_state = {
            TargetState.PICKED: "picked",
            TargetState.FAILED: "failed",
            TargetState.SKIPPED: "skipped",
        }.get(st, "target")
        berries = tuple(
            replace(b, state=berry_state) if b.berry_id == key else b for b in self._scene.berries
        )
        self._scene = replace(self._scene, berries=berries, version=self._scene.version + 1)

    def _release_target(self, arm: _Arm) -> None:
        if arm.target is not None and self._target_states.get(arm.target) is TargetState.ACTIVE:
            self._target_states[arm.target] = TargetState.PENDING
        arm.target = None
        arm.waypoints.clear()

    def _maybe_next_area(self, now: float) -> None:
        open_states = (TargetState.PENDING, TargetState.RETRY, TargetState.ACTIVE)
        if any(s in open_states for s in self._target_states.values()):
            return
        if any(a.move is not None or a.dwell_until_s is not None for a in self._arms.values()):
            return
        if self._drive is not None:
            return
        ahead = self._tour_ahead()
        self._image_areas += 1
        if not ahead:
            self._set_state(RunState.COMPLETED, "tour complete", now)
            for arm in self._arms.values():
                self._park(arm, now)
            return
        self._start_drive(ahead[0], now)

    def _start_drive(self, node: str, now: float) -> None:
        self._drive = (now, self._base_pose, self._node_pose(node))
        self._drive_to = node
        self._devices["platform"] = "normal"
        self._log(now, EventLevel.INFO, "platform", f"driving {self._base_node} -> {node}")

    def _advance_drive(self, now: float) -> None:
        assert self._drive is not None
        t0, a, b = self._drive
        f = min(1.0, (now - t0) / DRIVE_EDGE_S)
        self._base_pose = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), b[2])
        if f >= 1.0:
            self._drive = None
            self._base_node = self._drive_to
            if self._state is RunState.RUNNING:
                self._new_area(now)

    def _new_area(self, now: float) -> None:
        self._seed += 1
        fresh = default_scene(self._seed)
        self._scene = replace(fresh, map=self._scene.map, version=self._scene.version + 1)
        self._target_states.clear()
        self._target_attempts.clear()
        self._target_views.clear()
        self._assign_targets(now)

    # ---------------------------------------------------------------- helpers
    def _go(
        self, arm: _Arm, goal: Vec3, now: float, activity: str, *, on_waypoint: bool = True
    ) -> None:
        start = arm.where(now)
        arm.position = start
        arm.move = plan_move(start, goal, self._speed, self._accel)
        arm.move_start_s = now
        arm.activity = activity
        arm.on_waypoint = on_waypoint and bool(arm.waypoints) and arm.waypoints[0][1] == goal

    def _park(self, arm: _Arm, now: float) -> None:
        arm.waypoints = []
        self._go(arm, Vec3(arm.home_x_mm, 0.0, 0.0), now, "park")

    def _halt_all(self, now: float) -> None:
        """Quick stop: every axis holds where it is now."""
        for arm in self._arms.values():
            arm.position = arm.where(now)
            arm.move = None
            arm.dwell_until_s = None
        self._drive = None

    def _set_state(self, state: RunState, message: str, now: float) -> None:
        if state is not self._state:
            self._log(now, EventLevel.INFO, "coordinator", f"{self._state.value} -> {state.value}")
        self._state = state
        self._message = message

    def _log(self, now: float, level: EventLevel, source: str, message: str) -> None:
        self._events.append(Event(round(now - self._t0, 3), level, source, message))

    def _make_tour(self) -> list[str]:
        """The image areas in map order, every second row reversed (a boustrophedon tour)."""
        rows: dict[str, list[str]] = {}
        for name, _, _, kind in self._scene.map.nodes:
            if kind == "image_area":
                rows.setdefault(name.split("_")[0], []).append(name)
        tour: list[str] = []
        for i, names in enumerate(rows.values()):
            tour += names if i % 2 == 0 else names[::-1]
        return tour

    def _tour_ahead(self) -> tuple[str, ...]:
        if self._base_node not in self._tour:
            return tuple(self._tour)
        return tuple(self._tour[self._tour.index(self._base_node) + 1 :])

    def _node_pose(self, node: str | None) -> tuple[float, float, float]:
        for name, x, y, _ in self._scene.map.nodes:
            if name == node:
                return (x, y, 0.0)
        return (0.0, 0.0, 0.0)

    def _build_snapshot(self, now: float) -> Snapshot:
        arms = []
        for arm in self._arms.values():
            p = arm.where(now)
            arms.append(
                ArmView(
                    arm=arm.arm,
                    position_mm=(round(p.x, 2), round(p.y, 2), round(p.z, 2)),
                    speed_mm_s=round(arm.speed(now), 2),
                    health="faulted" if arm.fault else "normal",
                    fault_reason=arm.fault,
                    activity=arm.activity,
                    target_key=arm.target,
                    punnet_fill=arm.punnet_count / PUNNET_CAPACITY,
                    picked=arm.picked,
                )
            )
        gap = arms[1].position_mm[0] - arms[0].position_mm[0]
        finished = max(self._finished_targets, 1)
        attempted = self._finished_targets > 0
        sunlight = 180.0 + 60.0 * math.sin((now - self._t0) / 30.0)
        counters = Counters(
            picked=self._picked,
            targets=self._targets_seen,
            attempts=self._attempts,
            first_attempt_rate=self._first_ok / finished if attempted else None,
            two_attempt_rate=self._two_ok / finished if attempted else None,
            seconds_per_berry={
                a.arm.label: round(sum(a.cycles) / len(a.cycles), 2)
                for a in self._arms.values()
                if a.cycles
            },
            punnets_filled=self._punnets,
            sunlight=round(sunlight, 1),
            # Illustrative only: the real thresholds come from the light model (eqs 1-2).
            thresholds={"h_max": 10.0, "s_min": round(140 - 0.1 * sunlight, 1), "v_min": 60.0},
            image_areas=self._image_areas,
        )
        active = [
            v for k, v in self._target_views.items() if self._target_states.get(k) is not None
        ]
        return Snapshot(
            time_s=now,
            run_state=self._state,
            message=self._message,
            arms_mode=self._arms_mode,
            arms=tuple(arms),
            devices=dict(self._devices),
            counters=counters,
            targets=tuple(active),
            base_pose=self._base_pose,
            base_node=self._base_node,
            tour_ahead=self._tour_ahead(),
            rail_gap_mm=round(gap, 2),
            rail_violation=gap < self._safety_mm,
            cycle_times=tuple(self._cycles),
            events=tuple(self._events),
            frame_id=self._frame.frame_id if self._frame is not None else None,
        )
