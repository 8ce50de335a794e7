"""A recording seen through the console's one seam (``harvestbot.state.RobotLink``): the
snapshot, scene and camera frame of the robot at the play head's time.

The arms stand where the transforms put the grippers, with the speed and health of their status;
the base where ``world -> base`` says; the event log, counters and cycle times are those of the
log and attempt records up to that time; the 3D view's berries are the detections of the image
area's first frame (the whole area: later frames look again at parts of it), coloured by what the
attempts up to then did to them (an attempt at none of them shows at its own target); the camera
panel shows the newest frame with its detections. ``send`` commands nothing: a recording cannot
be commanded (the console is built without controls; a command that arrives anyway is logged and
dropped).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import cv2
import numpy as np

from harvestbot.core.types import ArmId
from harvestbot.recording.player import Player
from harvestbot.recording.timeline import Timeline
from harvestbot.state import (
    ArmView,
    BerryView,
    Command,
    Counters,
    Event,
    EventLevel,
    FrameView,
    MapView,
    Progress,
    RunState,
    SceneView,
    Snapshot,
)

log = logging.getLogger("harvestbot.replay")

#: Events in a snapshot (the console shows the newest twelve).
EVENTS = 40
#: A gripper action is the arm's activity for this long after it was recorded (robot s).
ACTION_S = 1.0
#: An attempt is at a detection when its perceived target lies this close to it (mm).
MATCH_MM = 25.0
#: The outcome of an attempt as the 3D view's berry state.
BERRY_STATE = {"picked": "picked", "failed": "failed", "skipped": "skipped"}
NO_MAP = MapView(nodes=(), edges=())
#: A berry's diameter when its record has none (mm).
DIAMETER_MM = 30.0


class ReplayLink:
    """A ``RobotLink`` over a recording at ``player``'s time (see the module docstring)."""

    def __init__(self, timeline: Timeline, player: Player) -> None:
        self.timeline = timeline
        self.player = player
        self.refused: list[Command] = []
        self._lock = threading.Lock()
        self._scene_key: tuple[Any, ...] | None = None
        self._scene = SceneView(version=0, boxes=(), berries=(), map=NO_MAP)
        self._frame_index: int | None = None
        self._frame: FrameView | None = None
        rows = {a.get("row_name") for a in timeline.areas.values if a.get("row_name")}
        self._rows = sorted(str(r) for r in rows)
        self._areas = len({a["area_id"] for a in timeline.areas.values})
        self._first_frame: dict[Any, int] = {}  # area id -> index of its first perceived frame
        for i, result in enumerate(timeline.perception.values):
            self._first_frame.setdefault(result.get("area_id"), i)

    # ------------------------------------------------------------------ RobotLink
    def snapshot(self) -> Snapshot:
        """The robot as recorded at the play head's time."""
        tl, t = self.timeline, self.player.now()
        attempts = tl.attempts.until(t)
        picked = [a for a in attempts if a["outcome"] == "picked"]
        targets = {(a["area_id"], a["target_key"]) for a in attempts}
        first = [a for a in attempts if int(a["attempt"]) == 1]
        first_ok = sum(1 for a in first if a["outcome"] == "picked")
        ended = [a for a in tl.areas.until(t) if a.get("event") == "end"]
        sun = tl.sunlight.last(t)
        counters = Counters(
            picked=len(picked), targets=len(targets), attempts=len(attempts),
            first_attempt_rate=first_ok / len(first) if first else None,
            two_attempt_rate=len({(a["area_id"], a["target_key"]) for a in picked}) / len(targets)
            if targets else None,
            image_areas=len(ended), sunlight=None if sun is None else float(sun["sunlight"]),
            interrupted=sum(1 for a in attempts if a["outcome"] == "interrupted"),
        )  # fmt: skip
        arms = tuple(self._arm(a, t, attempts) for a in tl.arms())
        pose = tl.poses.last(t)
        lines = tl.log.until(t)[-EVENTS:]
        area = self._current_area(t)
        gap = abs(arms[0].position_mm[0] - arms[1].position_mm[0]) if len(arms) == 2 else None
        run_ids = [int(a["run_id"]) for a in tl.areas.values[:1]]
        return Snapshot(
            time_s=t,
            run_state=self._run_state(t),
            message=f"replay of {tl.path.name}: the robot cannot be commanded from here",
            arms_mode=len(arms),
            arms=arms,
            devices={f"arm{a.arm.value}": _health(a) for a in arms},
            counters=counters,
            targets=(),
            base_pose=pose.base if pose is not None and pose.base is not None else (0.0, 0.0, 0.0),
            base_node=None if area is None else str(area["node"]),
            tour_ahead=(),
            rail_gap_mm=gap,
            rail_violation=False,
            cycle_times=tuple(
                (float(a["ended_s"]), int(a["arm"]), float(a["duration_s"])) for a in picked
            ),
            events=tuple(Event(e.time_s, EventLevel(e.level), e.source, e.message) for e in lines),
            sampled_at_s=time.monotonic(),
            run_id=run_ids[0] if run_ids else None,
            progress=self._progress(t, area, len(ended), len(picked), len(targets)),
            run_started_s=tl.start_s,
            speed=self.player.speed if self.player.playing else 0.0,
        )

    def scene(self) -> SceneView:
        """The detections of the current image area's first frame, as berries (arm frame)."""
        tl, t = self.timeline, self.player.now()
        area = self._current_area(t)
        i = -1 if area is None else self._first_frame.get(area["area_id"], -1)
        result = tl.perception.values[i] if i >= 0 and tl.perception.times[i] <= t else None
        attempts = (
            [a for a in tl.attempts.until(t) if a["area_id"] == area["area_id"]]
            if area is not None
            else []
        )
        key = (None if result is None else i, len(attempts))
        with self._lock:
            if key != self._scene_key:
                self._scene_key = key
                berries = () if result is None else _berries(result, attempts)
                self._scene = SceneView(
                    version=self._scene.version + 1, boxes=(), berries=berries, map=NO_MAP
                )
            return self._scene

    def frame(self) -> FrameView | None:
        """The newest perceived frame at the play head, with its detections."""
        tl = self.timeline
        i = tl.perception.index(self.player.now())
        with self._lock:
            if i == self._frame_index:
                return self._frame
            self._frame_index = i
            self._frame = None if i < 0 else _frame_view(tl, i)
            return self._frame

    def send(self, command: Command) -> None:
        """Nothing is commanded from a recording: the command is logged and dropped."""
        self.refused.append(command)
        log.warning("replay: %s ignored (a recording cannot be commanded)", command.kind.value)

    # ------------------------------------------------------------------ parts
    def _arm(self, arm: int, t: float, attempts: list[dict[str, Any]]) -> ArmView:
        tl = self.timeline
        pose = tl.poses.last(t)
        status = tl.arm_status[arm].last(t) or {}
        position = pose.grippers_mm.get(arm) if pose is not None else None
        if position is None:
            position = tuple(status.get("position_mm", (0.0, 0.0, 0.0)))
        action = tl.gripper_status[arm].last(t)
        action_t = tl.gripper_status[arm].times[tl.gripper_status[arm].index(t)] if action else None
        speed = float(status.get("speed_mm_s", 0.0))
        if action is not None and action_t is not None and t - action_t <= ACTION_S:
            activity = str(action["action"])
        else:
            activity = "moving" if speed > 1.0 else "idle"
        fills = [
            g["fill_fraction"] for g in tl.gripper_status[arm].until(t) if "fill_fraction" in g
        ]
        return ArmView(
            arm=ArmId(arm),
            position_mm=(float(position[0]), float(position[1]), float(position[2])),
            speed_mm_s=speed,
            health=str(status.get("health", "normal")),
            fault_reason=status.get("fault_reason"),
            activity=activity,
            target_key=None,
            punnet_fill=float(fills[-1]) if fills else 0.0,
            picked=sum(1 for a in attempts if a["outcome"] == "picked" and int(a["arm"]) == arm),
        )

    def _current_area(self, t: float) -> dict[str, Any] | None:
        """The image area being harvested at ``t`` (None while the base drives)."""
        area = self.timeline.areas.last(t)
        return area if area is not None and area.get("event") == "start" else None

    def _run_state(self, t: float) -> RunState:
        """Running until the recording's end; then how the run ended, as its log says."""
        tl = self.timeline
        if t < tl.end_s:
            return RunState.RUNNING
        ends = [e.message for e in tl.log.values if e.source == "coordinator"]
        last = ends[-1] if ends else ""
        for word, state in (
            ("completed", RunState.COMPLETED), ("emergency", RunState.ESTOPPED),
            ("fault", RunState.FAULTED),
        ):  # fmt: skip
            if word in last:
                return state
        return RunState.STOPPED

    def _progress(
        self, t: float, area: dict[str, Any] | None, done: int, picked: int, attempted: int
    ) -> Progress:
        row = None if area is None else area.get("row_name")
        tl = self.timeline
        return Progress(
            row=self._rows.index(row) + 1 if row in self._rows else 0,
            rows=len(self._rows),
            row_name=row,
            area=int(area["seq"]) + 1 if area is not None else 0,
            areas=self._areas,
            areas_done=done,
            done_nodes=(),
            picked=picked,
            attempted=attempted,
            expected=None,
            punnets=0,
            elapsed_s=t - tl.start_s,
            remaining_s=tl.end_s - t,
        )


def _health(arm: ArmView) -> str:
    if arm.health == "faulted":
        return f"faulted: {arm.fault_reason or 'no reason recorded'}"
    return arm.health


def _berries(result: dict[str, Any], attempts: list[dict[str, Any]]) -> tuple[BerryView, ...]:
    """The frame's 3D detections, each in the state of the last attempt at it, and the targets
    of attempts at none of them."""
    out = []
    matched: set[int] = set()
    for n, d in enumerate(result.get("detections", ())):
        xyz = d.get("xyz_mm")
        if xyz is None:
            continue
        state = "hanging"
        for k, a in enumerate(attempts):
            if a.get("x_mm") is not None and math.dist(xyz, _xyz(a)) <= MATCH_MM:
                state = BERRY_STATE.get(str(a["outcome"]), "target")
                matched.add(k)
        out.append(
            BerryView(
                berry_id=f"f{result['frame_id']}-d{n}", position_mm=_xyz(xyz),
                diameter_mm=float(d.get("diameter_mm") or DIAMETER_MM),
                ripeness=float(d.get("ripeness", 1.0)), state=state,
            )
        )  # fmt: skip
    last: dict[str, dict[str, Any]] = {}
    for k, a in enumerate(attempts):
        if k not in matched and a.get("x_mm") is not None:
            last[str(a["target_key"])] = a
    for key, a in last.items():
        out.append(
            BerryView(
                berry_id=f"attempt-{key}", position_mm=_xyz(a),
                diameter_mm=float(a.get("diameter_mm") or DIAMETER_MM), ripeness=1.0,
                state=BERRY_STATE.get(str(a["outcome"]), "target"),
            )
        )  # fmt: skip
    return tuple(out)


def _xyz(v: Any) -> tuple[float, float, float]:
    """A position (mm) from a detection's ``xyz_mm`` list or an attempt row's columns."""
    x, y, z = (v["x_mm"], v["y_mm"], v["z_mm"]) if isinstance(v, dict) else v
    return (float(x), float(y), float(z))


def _frame_view(tl: Timeline, i: int) -> FrameView | None:
    result = tl.perception.values[i]
    jpeg = tl.images.get(tl.perception.times[i])
    if jpeg is None:
        return None  # the recorder dropped that frame's image
    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    dets = tuple(
        ((int(b[0]), int(b[1]), int(b[2]), int(b[3])), float(d["score"]))
        for d in result.get("detections", ())
        for b in (d["bbox_px"],)
    )
    return FrameView(
        frame_id=int(result["frame_id"]),
        time_s=float(result["time_s"]),
        image_bgr=np.asarray(bgr, np.uint8),
        scale=1.0,
        detections=dets,
        points_mm=np.zeros((0, 3), np.float32),
        colors_rgb=np.zeros((0, 3), np.uint8),
    )
