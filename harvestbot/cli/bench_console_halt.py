"""``harvestbot bench console --sim``: press-to-halt of the console's EMERGENCY STOP during Home,
Reset, a jog and a pick, on the real controller driving the simulated robot (issue 18).

Per trial the robot is reset (homed, idle), the state is entered (Home after a run was started
and stopped with the arms out; Reset of every device after a run was e-stopped with the arms
out; manual mode and a 50 mm jog; a started run with an arm moving), and once a drive moves the
e-stop is clicked as a browser does: a GuiUpdateMessage on an operator's websocket. Measured:

- **halted (simulated s)**: from the click to the moment every drive of the CAN emulator (both
  arms' x, y, z and the punnet station) stands still: the end of the last drive's demand
  profile (its quick-stop ramp), read once all stand still, on the simulated clock; the base is
  polled (it does not move in these states). The polled time is kept as an upper bound;
- **shown (wall s)**: from the click to the websocket delivering the run-state badge
  ``estopped`` to that browser.

Target: halted within 0.100 s simulated, shown within 0.5 s wall.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Callable
from typing import Any

from harvestbot.core.types import ArmId
from harvestbot.state import Command, CommandKind, RobotLink, RunState

HALT_TARGET_S = 0.100
SHOWN_TARGET_S = 0.5
STATES = ("home", "reset", "jog", "pick")
#: A drive moves when its profile velocity is not 0 (counts/s); waits for a state (wall s).
STATE_TIMEOUT_S = 120.0
POLL_S = 0.0005
READY_ATTEMPTS = 3
#: Wall seconds a run goes on before Home/Reset trials stop it: the arms are then out.
AWAY_S = 1.0
#: Wall seconds for a stopped run's task to end (Reset is refused while it runs).
SETTLE_S = 1.0
ESTOPPED_BADGE = b'data-state="estopped"'
#: Wall seconds from the first drive moving to the press (Home then e-stop 0.3 s later, as the
#: issue found it; a 50 mm jog lasts 0.8 s simulated, so it is caught mid-way).
PRESS_AFTER_S = {"home": 0.3, "reset": 0.3, "jog": 0.1, "pick": 0.0}


class BadgeWatcher:
    """Reads everything a browser's websocket receives; notes when the e-stop badge arrives."""

    def __init__(self, ws: Any) -> None:
        self._ws = ws
        self._stop = threading.Event()
        self._armed_at: float | None = None
        self.shown_at: float | None = None
        self._thread = threading.Thread(target=self._read, name="badge-watcher", daemon=True)
        self._thread.start()

    def arm(self) -> None:
        """Look for the badge from now on."""
        self.shown_at = None
        self._armed_at = time.perf_counter()

    def _read(self) -> None:
        from harvestbot.cli.bench_console_edge import _messages_of

        while not self._stop.is_set():
            try:
                window = self._ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            looking = self._armed_at is not None and self.shown_at is None
            if looking and ESTOPPED_BADGE in _messages_of(window):
                self.shown_at = time.perf_counter()

    def close(self) -> None:
        """Stop reading."""
        self._stop.set()
        self._thread.join(1.0)


def _wait(ok: Callable[[], bool], what: str, timeout_s: float = STATE_TIMEOUT_S) -> None:
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        if ok():
            return
        time.sleep(POLL_S)
    raise RuntimeError(f"{what}: not reached within {timeout_s} s")


class TimedLink:
    """A RobotLink that notes when the console hands it the emergency stop (wall and sim)."""

    def __init__(self, inner: RobotLink, clock: Any) -> None:
        self._inner = inner
        self._clock = clock
        self.estop_at: tuple[float, float] | None = None

    def snapshot(self) -> Any:
        return self._inner.snapshot()

    def scene(self) -> Any:
        return self._inner.scene()

    def frame(self) -> Any:
        return self._inner.frame()

    def send(self, command: Command) -> None:
        if command.kind is CommandKind.EMERGENCY_STOP and self.estop_at is None:
            self.estop_at = (time.perf_counter(), self._clock.now())
        self._inner.send(command)


class SimAxes:
    """Every drive of the CAN emulator and the base, read on the simulated clock."""

    def __init__(self, rig: Any) -> None:
        self._drives = rig.extras["can"].drives
        self._platform = rig.platform
        self.clock = rig.clock

    def profile_end(self) -> float:
        """Simulated time at which the last drive's demand trajectory ends."""
        return max(d.motion.end_time for d in self._drives.values())

    def moving(self) -> list[str]:
        """Names of what moves now."""
        now = self.clock.now()
        out = [n for n, d in self._drives.items() if d.velocity != 0 or d.motion.velocity(now)]
        if self._platform.moving:
            out.append("base")
        return out


def _enter(state: str, link: RobotLink, axes: SimAxes) -> None:
    """Put the robot into ``state`` with something moving. Home and Reset start with the arms
    out in the row (a run started, then stopped or e-stopped), so homing has a way to go."""
    send = link.send
    if state in ("home", "reset"):
        _start_picking(link)
        time.sleep(AWAY_S)
        send(Command(CommandKind.STOP if state == "home" else CommandKind.EMERGENCY_STOP,
                     source="bench"))  # fmt: skip
        at_rest = RunState.STOPPED if state == "home" else RunState.ESTOPPED
        _wait(lambda: link.snapshot().run_state is at_rest and not axes.moving(), "arms out")
        time.sleep(SETTLE_S)  # the run's task winds down after the state changed
        send(Command(CommandKind.HOME if state == "home" else CommandKind.RESET, source="bench"))
    elif state == "jog":
        send(Command(CommandKind.MANUAL, source="bench", on=True))
        _wait(lambda: link.snapshot().run_state is RunState.MANUAL, "manual mode")
        send(Command(CommandKind.JOG, source="bench", arm=ArmId(1), delta_mm=(50.0, 0.0, 0.0)))
    else:
        _start_picking(link)
    _wait(lambda: bool(axes.moving()), f"{state}: a drive moving")
    time.sleep(PRESS_AFTER_S[state])
    _wait(lambda: bool(axes.moving()), f"{state}: a drive still moving")


def _start_picking(link: RobotLink) -> None:
    link.send(Command(CommandKind.START, source="bench", resume=False))
    _wait(lambda: link.snapshot().run_state is RunState.RUNNING, "running")
    _wait(
        lambda: any(a.activity not in ("idle", "") for a in link.snapshot().arms),
        "an arm picking",
    )


def _ready(link: RobotLink, axes: SimAxes) -> None:
    """Reset (which homes) and wait until idle with nothing moving; a reset that fails (on a
    loaded machine an emulated drive may miss a heartbeat) is repeated."""
    for attempt in range(READY_ATTEMPTS):
        link.send(Command(CommandKind.RESET, source="bench"))
        time.sleep(0.2)
        try:
            _wait(
                lambda: link.snapshot().run_state is RunState.IDLE and not axes.moving(),
                "idle after reset",
                STATE_TIMEOUT_S / READY_ATTEMPTS,
            )
        except RuntimeError:
            if attempt == READY_ATTEMPTS - 1:
                raise
            continue
        time.sleep(0.2)  # the reset command's task ends after the state turns idle
        return


def measure_halts(
    link: TimedLink, rig: Any, press: Callable[[], None], watcher: BadgeWatcher, trials: int
) -> dict[str, list[dict[str, Any]]]:
    """Press-to-halt in each state, ``trials`` times each (``link``: the console's)."""
    axes = SimAxes(rig)
    out: dict[str, list[dict[str, Any]]] = {s: [] for s in STATES}
    for state in STATES:
        for _ in range(trials):
            _ready(link, axes)
            _enter(state, link, axes)
            moving = axes.moving()
            watcher.arm()
            link.estop_at = None
            t0, s0 = time.perf_counter(), axes.clock.now()
            press()
            _wait(lambda: not axes.moving(), f"{state}: every axis halted", 60.0)
            polled_sim = axes.clock.now() - s0
            halted_sim = max(0.0, axes.profile_end() - s0)
            _wait(lambda: watcher.shown_at is not None, f"{state}: badge shown", 30.0)
            assert watcher.shown_at is not None and link.estop_at is not None
            sent_wall, sent_sim = link.estop_at
            out[state].append(
                {
                    "halted_sim_s": round(halted_sim, 4),
                    "halted_polled_sim_s": round(polled_sim, 4),
                    "sent_wall_s": round(sent_wall - t0, 4),
                    "halted_after_sent_sim_s": round(halted_sim - (sent_sim - s0), 4),
                    "shown_wall_s": round(watcher.shown_at - t0, 3),
                    "moving_at_press": moving,
                    "run_state": link.snapshot().run_state.value,
                }
            )
    return out


def summarise(per_state: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Median and max per state, and whether each target is met."""
    rows: dict[str, Any] = {}
    for state, trials in per_state.items():
        halted = [t["halted_sim_s"] for t in trials]
        shown = [t["shown_wall_s"] for t in trials]
        sent = [t["sent_wall_s"] for t in trials]
        polled = [t["halted_polled_sim_s"] for t in trials]
        after = [t["halted_after_sent_sim_s"] for t in trials]
        rows[state] = {
            "trials": len(trials),
            "halted_sim_ms_median": round(1000 * statistics.median(halted), 1),
            "halted_sim_ms_max": round(1000 * max(halted), 1),
            "halted_polled_sim_ms_max": round(1000 * max(polled), 1),
            "shown_wall_ms_median": round(1000 * statistics.median(shown), 1),
            "shown_wall_ms_max": round(1000 * max(shown), 1),
            "click_to_sent_wall_ms_max": round(1000 * max(sent), 1),
            "sent_to_halted_sim_ms_max": round(1000 * max(after), 1),
            "halted_ok": max(halted) <= HALT_TARGET_S,
            "shown_ok": max(shown) <= SHOWN_TARGET_S,
            "moving_at_press": sorted({n for t in trials for n in t["moving_at_press"]}),
        }
    return rows


def report_halts(rows: dict[str, Any]) -> list[str]:
    """Lines for a person."""
    ok = {True: "OK", False: "MISSED"}
    lines = [
        f"press-to-halt (e-stop clicked over the websocket; targets: every axis halted <= "
        f"{1000 * HALT_TARGET_S:.0f} ms simulated, shown <= {1000 * SHOWN_TARGET_S:.0f} ms wall):"
    ]
    for state, r in rows.items():
        lines.append(
            f"  {state:6s} halted median {r['halted_sim_ms_median']} ms, max "
            f"{r['halted_sim_ms_max']} ms sim ({ok[r['halted_ok']]}; polled max "
            f"{r['halted_polled_sim_ms_max']} ms); shown median "
            f"{r['shown_wall_ms_median']} ms, max {r['shown_wall_ms_max']} ms wall "
            f"({ok[r['shown_ok']]}); {r['trials']} trials; moving: "
            f"{', '.join(r['moving_at_press'])}; of which click -> link.send max "
            f"{r['click_to_sent_wall_ms_max']} ms wall, link.send -> halted max "
            f"{r['sent_to_halted_sim_ms_max']} ms sim"
        )
    return lines
