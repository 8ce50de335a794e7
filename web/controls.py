"""The per-client GUI: the token entry of a viewer and the controls of an operator.

Everything here is added to ``client.gui`` (never ``server.gui``), so only that browser has the
widgets, and viser routes their messages only from that browser. Each callback runs on viser's
thread pool; it checks the gate again (defence in depth), checks every value the browser sent
(finite, in range, one of the offered options), then does one thing: ``send`` a Command on the
link. It never touches controller state. The emergency stop also has a direct path
(``press_estop``), which the console's edge calls on viser's loop before anything queued.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import viser

from harvestbot.core.types import ArmId
from harvestbot.state import Command, CommandKind, RobotLink
from web.audit import log, who
from web.auth import Attempt, OperatorGate, source_of
from web.guard import ClientGuard

#: Jog steps an operator may choose (mm); a step outside this range is refused, not clamped.
JOG_MIN_MM, JOG_MAX_MM, JOG_DEFAULT_MM = 1.0, 50.0, 10.0
#: Longest scene path accepted from the text box.
MAX_PATH_CHARS = 500
_JOG_AXES = {"-X": (-1, 0, 0), "+X": (1, 0, 0), "-Y": (0, -1, 0), "+Y": (0, 1, 0)}
_JOG_AXES |= {"-Z": (0, 0, -1), "+Z": (0, 0, 1)}
#: The device dropdown's first entry: reset every faulted device (and clear an e-stop).
RESET_ALL = "all faulted devices"
#: The node dropdown's only entry when the map gives no neighbour.
NO_NODE = "-"
#: Order values that put the client's widgets above the shared panels.
ORDER_LOGIN = -100.0
ORDER_CONTROLS = -90.0
_RUN_KINDS = {
    "Start": CommandKind.START,
    "Pause": CommandKind.PAUSE,
    "Continue": CommandKind.CONTINUE,
    "Stop": CommandKind.STOP,
}
_ARMS = {"One arm": 1, "Two arms": 2}


class Refused(ValueError):
    """A value from the browser that no Command may carry (the message says which and why)."""


class ClientControls:
    """The widgets of one browser: a token entry (viewer) or the controls (operator)."""

    def __init__(
        self,
        client: viser.ClientHandle,
        link: RobotLink,
        gate: OperatorGate,
        guard: ClientGuard,
        *,
        devices: Callable[[], list[str]],
        nodes: Callable[[], list[str]],
        on_sent: Callable[[Command], None] | None = None,
        remote: str | None = None,
    ) -> None:
        self.client = client
        self.client_id = client.client_id
        self.remote = remote
        self.who = who(self.client_id, remote)
        self.last_sent: CommandKind | None = None
        self._estop_uuid: str | None = None
        self._link = link
        self._gate = gate
        self._guard = guard
        self._devices = devices
        self._nodes = nodes
        self._on_sent = on_sent
        self._login: list[Any] = []
        self._controls: list[Any] = []
        self.buttons: dict[str, Any] = {}
        if gate.token_required:
            self._show_login()
        else:
            gate.grant_local(self.client_id)
            self._show_controls()

    # ------------------------------------------------------------------ viewer
    def _show_login(self) -> None:
        with self.client.atomic():  # see _show_controls
            self._build_login()

    def _build_login(self) -> None:
        gui = self.client.gui
        folder = gui.add_folder("Operator login", order=ORDER_LOGIN)
        with folder:
            note = gui.add_markdown(
                "**Read-only viewer.** Enter the operator token to get the controls."
            )
            token = gui.add_text("Operator token", initial_value="")
            unlock = gui.add_button("Unlock controls", icon=viser.Icon.LOCK_OPEN)
        self._login = [folder, note, token, unlock]
        self._guard.give(self.client_id, token, unlock)
        self.buttons["unlock"] = unlock
        self._token_box = token

        @unlock.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id not in (None, self.client_id):
                return
            candidate = self._token_box.value
            self._token_box.value = ""  # type: ignore[misc]  # never leave the token in the page
            result = self._gate.attempt(self.client_id, candidate, source_of(self.remote))
            if result.outcome is Attempt.GRANTED:
                log.info("%s: login: entered the operator token", self.who)
                self._guard.take_back(self.client_id, token, unlock)
                for handle in reversed(self._login):
                    handle.remove()
                self._login = []
                self._show_controls()
                self.client.add_notification(
                    "Controls unlocked", "You are an operator.", auto_close_seconds=3.0
                )
            else:
                why = "Wrong token." if result.outcome is Attempt.WRONG else "Too many attempts."
                log.warning(
                    "%s: login refused: %s (retry after %.0f s)", self.who, why.lower()[:-1],
                    result.retry_after_s,
                )  # fmt: skip
                self.client.add_notification(
                    why, f"Try again in {result.retry_after_s:.0f} s.", color="red",
                    auto_close_seconds=4.0,
                )  # fmt: skip

    # ------------------------------------------------------------------ operator
    def _show_controls(self) -> None:
        # One batch to the browser: it shows no button before the guard knows the button is
        # this client's and its callback is attached (a click in between used to be dropped:
        # "ignored a widget update for a widget it was not given").
        with self.client.atomic():
            self._build_controls()

    def _build_controls(self) -> None:
        gui = self.client.gui
        added: list[Any] = []
        folder = gui.add_folder("Controls", order=ORDER_CONTROLS)
        added.append(folder)
        with folder:
            estop = gui.add_button(
                "EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP,
                hint="quick stop of every axis",
            )  # fmt: skip
            run = gui.add_button_group("Run", ("Start", "Pause", "Continue", "Stop"))
            fresh = gui.add_button(
                "Start a new run", icon=viser.Icon.PLAYER_PLAY, color="gray",
                hint="Start continues a stopped run (the status says which); this begins anew",
            )  # fmt: skip
            restocked = gui.add_button(
                "Station restocked", icon=viser.Icon.BOX, color="gray",
                hint="empty punnets loaded on the station: a waiting run goes on",
            )  # fmt: skip
            # Only the emergency stop is red (viser's default colour): the others are grey.
            home = gui.add_button("Home", icon=viser.Icon.HOME, color="gray")
            arms = gui.add_button_group("Arms", ("One arm", "Two arms"))
            device = gui.add_dropdown("Device", (RESET_ALL, *self._devices()))
            reset = gui.add_button("Reset device", icon=viser.Icon.REFRESH, color="gray")
            added += [estop, run, fresh, restocked, home, arms, device, reset]
        manual_folder = gui.add_folder("Manual", order=ORDER_CONTROLS + 1, expand_by_default=False)
        added.append(manual_folder)
        with manual_folder:
            manual = gui.add_checkbox("Manual mode", initial_value=False)
            arm = gui.add_dropdown("Jog arm", ("arm1", "arm2"))
            step = gui.add_slider(
                "Step (mm)", min=JOG_MIN_MM, max=JOG_MAX_MM, step=1.0, initial_value=JOG_DEFAULT_MM
            )
            jog = gui.add_button_group("Jog", tuple(_JOG_AXES))
            node = gui.add_dropdown("Drive to node", tuple(self._nodes()) or (NO_NODE,))
            drive = gui.add_button("Drive one edge", icon=viser.Icon.ROUTE)
            added += [manual, arm, step, jog, node, drive]
        sim_folder = gui.add_folder("Simulation", order=ORDER_CONTROLS + 2, expand_by_default=False)
        added.append(sim_folder)
        with sim_folder:
            path = gui.add_text("Scene or farm file", initial_value="")
            load = gui.add_button("Load scene", icon=viser.Icon.FILE_IMPORT)
            lock = gui.add_button("Lock controls", icon=viser.Icon.LOCK)
            added += [path, load, lock]
        self._controls = added
        self._guard.give(self.client_id, *added)
        self.buttons.update(
            estop=estop, run=run, fresh=fresh, restocked=restocked, home=home, arms=arms,
            reset=reset, device=device,
            manual=manual, jog_arm=arm, step=step, jog=jog, node=node, drive=drive,
            path=path, load=load, lock=lock,
        )  # fmt: skip

        self._estop_uuid = estop._impl.uuid
        estop.on_click(self._cb(lambda: Command(CommandKind.EMERGENCY_STOP)))
        home.on_click(self._cb(lambda: Command(CommandKind.HOME)))
        fresh.on_click(self._cb(lambda: Command(CommandKind.START, resume=False)))
        restocked.on_click(self._cb(lambda: Command(CommandKind.RESTOCK)))
        run.on_click(self._cb(lambda: _run_command(run.value)))
        arms.on_click(self._cb(lambda: _arms_command(arms.value)))
        reset.on_click(self._cb(lambda: _reset_command(device.value, device.options)))
        manual.on_update(self._cb(lambda: _manual_command(manual.value)))
        jog.on_click(self._cb(lambda: _jog_command(arm.value, jog.value, step.value)))
        drive.on_click(self._cb(lambda: _drive_command(node.value, node.options)))
        load.on_click(self._cb(lambda: _load_command(path.value)))

        @lock.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id in (None, self.client_id) and self._gate.token_required:
                self.lock()

    def lock(self) -> None:
        """Give up control: remove the controls and show the token entry again."""
        self._gate.revoke(self.client_id)
        self._guard.take_back(self.client_id)
        for handle in reversed(self._controls):
            handle.remove()
        self._controls = []
        self.buttons.clear()
        self._estop_uuid = None
        log.info("%s: locked the controls", self.who)
        self._show_login()

    def accepts(self, uuid: str, value: object) -> bool:
        """Whether ``value`` has the type of this client's widget ``uuid`` (viser would otherwise
        fail casting it, in a task of its own, with a traceback)."""
        for handle in (*self._login, *self._controls):
            if handle._impl.uuid == uuid:
                return _same_kind(getattr(handle._impl, "value", None), value)
        return False

    def is_estop(self, uuid: str) -> bool:
        """Whether ``uuid`` is this client's EMERGENCY STOP button."""
        return uuid == self._estop_uuid

    def press_estop(self) -> bool:
        """The e-stop's direct path: send EMERGENCY_STOP now if this client is an operator.
        Returns whether it was sent."""
        return self._send(lambda: Command(CommandKind.EMERGENCY_STOP))

    def _send(self, make: Callable[[], Command | None]) -> bool:
        if not self._gate.is_operator(self.client_id):
            log.warning("%s: ignored a control event (not an operator)", self.who)
            return False
        try:
            command = make()
        except Refused as e:
            log.warning("%s: refused a control value: %s", self.who, e)
            return False
        if command is None:
            return False
        command = replace(command, source=f"console:{self.client_id}")
        self._link.send(command)
        self.last_sent = command.kind
        if self._on_sent is not None:
            self._on_sent(command)
        return True

    def _cb(self, make: Callable[[], Command | None]) -> Callable[[viser.GuiEvent[Any]], None]:
        """A callback that sends ``make()`` if the click came from this operator."""

        def callback(event: viser.GuiEvent[Any]) -> None:
            # event.client_id is None only for in-process value changes (tests, the console).
            if event.client_id not in (None, self.client_id):
                return
            self._send(make)

        return callback

    def update_options(self, devices: list[str], nodes: list[str]) -> None:
        """Refresh the device and node dropdowns (devices appear, the base moves)."""
        for key, options in (("device", [RESET_ALL, *devices]), ("node", nodes)):
            handle = self.buttons.get(key)
            if handle is not None and options and tuple(handle.options) != tuple(options):
                handle.options = tuple(options)


def _same_kind(current: object, value: object) -> bool:
    """``value`` may replace ``current`` (a widget's value): same type, an int for a float."""
    if isinstance(current, bool) or isinstance(value, bool):
        return isinstance(current, bool) and isinstance(value, bool)
    if isinstance(current, float):
        return isinstance(value, int | float)
    return current is not None and isinstance(value, type(current))


def _text(value: object, what: str, *, longest: int = MAX_PATH_CHARS) -> str:
    if not isinstance(value, str) or len(value) > longest or "\x00" in value:
        raise Refused(f"{what}: expected text of at most {longest} characters")
    return value


def _choice(value: object, options: object, what: str) -> str:
    text = _text(value, what)
    if not isinstance(options, tuple | list) or text not in options:
        raise Refused(f"{what}: {text[:40]!r} is not one of the offered options")
    return text


def _number(value: object, what: str, lo: float, hi: float) -> float:
    """``value`` as a float, refused unless finite and within [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Refused(f"{what}: expected a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x) or not lo <= x <= hi:
        raise Refused(f"{what}: {x!r} is not a finite number in {lo:g}..{hi:g}")
    return x


def _run_command(label: object) -> Command:
    return Command(_RUN_KINDS[_choice(label, tuple(_RUN_KINDS), "Run")])


def _arms_command(label: object) -> Command:
    return Command(CommandKind.SET_ARMS, arms=_ARMS[_choice(label, tuple(_ARMS), "Arms")])


def _reset_command(device: object, options: object) -> Command:
    name = _choice(device, options, "Device")
    return Command(CommandKind.RESET, device=None if name == RESET_ALL else name)


def _manual_command(on: object) -> Command:
    if not isinstance(on, bool):
        raise Refused(f"Manual mode: expected true or false, got {type(on).__name__}")
    return Command(CommandKind.MANUAL, on=on)


def _jog_command(arm_label: object, axis: object, step_mm: object) -> Command:
    direction = _JOG_AXES[_choice(axis, tuple(_JOG_AXES), "Jog")]
    arm = _choice(arm_label, ("arm1", "arm2"), "Jog arm")
    step = _number(step_mm, "Step (mm)", JOG_MIN_MM, JOG_MAX_MM)
    delta = (direction[0] * step, direction[1] * step, direction[2] * step)
    return Command(CommandKind.JOG, arm=ArmId(int(arm[-1])), delta_mm=delta)


def _drive_command(node: object, options: object) -> Command:
    name = _choice(node, options, "Drive to node")
    if name == NO_NODE:
        raise Refused("Drive to node: the map gives no node to drive to")
    return Command(CommandKind.DRIVE_EDGE, node=name)


def _load_command(path: object) -> Command | None:
    text = _text(path, "Scene or farm file").strip()
    return Command(CommandKind.LOAD_SCENE, path=text) if text else None
