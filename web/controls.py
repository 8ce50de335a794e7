"""The per-client GUI: the token entry of a viewer and the controls of an operator.

Everything here is added to ``client.gui`` (never ``server.gui``), so only that browser has the
widgets, and viser routes their messages only from that browser. Each callback runs on viser's
thread pool; it checks the gate again (defence in depth), then does one thing: ``send`` a
Command on the link. It never touches controller state.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import viser

from harvestbot.core.types import ArmId
from harvestbot.state import Command, CommandKind, RobotLink
from web.auth import Attempt, OperatorGate
from web.guard import ClientGuard

log = logging.getLogger("web.console")

#: Jog steps an operator may choose (mm); anything else a client sends is clamped to this range.
JOG_MIN_MM, JOG_MAX_MM, JOG_DEFAULT_MM = 1.0, 50.0, 10.0
#: Longest scene path accepted from the text box.
MAX_PATH_CHARS = 500
_JOG_AXES = {"-X": (-1, 0, 0), "+X": (1, 0, 0), "-Y": (0, -1, 0), "+Y": (0, 1, 0)}
_JOG_AXES |= {"-Z": (0, 0, -1), "+Z": (0, 0, 1)}
#: The device dropdown's first entry: reset every faulted device (and clear an e-stop).
RESET_ALL = "all faulted devices"
#: Order values that put the client's widgets above the shared panels.
ORDER_LOGIN = -100.0
ORDER_CONTROLS = -90.0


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
    ) -> None:
        self.client = client
        self.client_id = client.client_id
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
            result = self._gate.attempt(self.client_id, candidate)
            if result.outcome is Attempt.GRANTED:
                log.info("client %s entered the operator token", self.client_id)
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
                log.warning("client %s: %s", self.client_id, why.lower())
                self.client.add_notification(
                    why, f"Try again in {result.retry_after_s:.0f} s.", color="red",
                    auto_close_seconds=4.0,
                )  # fmt: skip

    # ------------------------------------------------------------------ operator
    def _show_controls(self) -> None:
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
            node = gui.add_dropdown("Drive to node", tuple(self._nodes()) or ("-",))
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

        estop.on_click(self._cb(lambda: Command(CommandKind.EMERGENCY_STOP)))
        home.on_click(self._cb(lambda: Command(CommandKind.HOME)))
        fresh.on_click(self._cb(lambda: Command(CommandKind.START, resume=False)))
        restocked.on_click(self._cb(lambda: Command(CommandKind.RESTOCK)))
        run.on_click(self._cb(lambda: _run_command(str(run.value))))
        arms.on_click(self._cb(lambda: Command(CommandKind.SET_ARMS, arms=_arms_of(arms.value))))
        reset.on_click(self._cb(lambda: _reset_command(str(device.value))))
        manual.on_update(self._cb(lambda: Command(CommandKind.MANUAL, on=bool(manual.value))))
        jog.on_click(self._cb(lambda: _jog_command(str(arm.value), str(jog.value), step.value)))
        drive.on_click(self._cb(lambda: Command(CommandKind.DRIVE_EDGE, node=str(node.value))))
        load.on_click(self._cb(lambda: _load_command(str(path.value))))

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
        self._show_login()

    def _cb(self, make: Callable[[], Command | None]) -> Callable[[viser.GuiEvent[Any]], None]:
        """A callback that sends ``make()`` if the click came from this operator."""

        def callback(event: viser.GuiEvent[Any]) -> None:
            # event.client_id is None only for in-process value changes (tests, the console).
            if event.client_id not in (None, self.client_id):
                return
            if not self._gate.is_operator(self.client_id):
                log.warning(
                    "ignored a control event from client %s (not an operator)", self.client_id
                )
                return
            command = make()
            if command is None:
                return
            command = replace(command, source=f"console:{self.client_id}")
            self._link.send(command)
            if self._on_sent is not None:
                self._on_sent(command)

        return callback

    def update_options(self, devices: list[str], nodes: list[str]) -> None:
        """Refresh the device and node dropdowns (devices appear, the base moves)."""
        for key, options in (("device", [RESET_ALL, *devices]), ("node", nodes)):
            handle = self.buttons.get(key)
            if handle is not None and options and tuple(handle.options) != tuple(options):
                handle.options = tuple(options)


def _run_command(label: str) -> Command | None:
    kind = {
        "Start": CommandKind.START,
        "Pause": CommandKind.PAUSE,
        "Continue": CommandKind.CONTINUE,
        "Stop": CommandKind.STOP,
    }.get(label)
    return None if kind is None else Command(kind)


def _reset_command(device: str) -> Command:
    return Command(CommandKind.RESET, device=None if device == RESET_ALL else device)


def _arms_of(label: str) -> int:
    return 1 if label == "One arm" else 2


def _jog_command(arm_label: str, axis: str, step_mm: float) -> Command | None:
    direction = _JOG_AXES.get(axis)
    if direction is None or arm_label not in ("arm1", "arm2"):
        return None
    step = min(max(float(step_mm), JOG_MIN_MM), JOG_MAX_MM)
    delta = (direction[0] * step, direction[1] * step, direction[2] * step)
    return Command(CommandKind.JOG, arm=ArmId(int(arm_label[-1])), delta_mm=delta)


def _load_command(path: str) -> Command | None:
    path = path.strip()
    if not path or len(path) > MAX_PATH_CHARS:
        return None
    return Command(CommandKind.LOAD_SCENE, path=path)
