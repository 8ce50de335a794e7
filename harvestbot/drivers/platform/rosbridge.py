"""The real base (Thorvald, ROS) driven over rosbridge v2: JSON frames over a websocket.

On ``connect`` the driver advertises the velocity topic (``platform.cmd_vel_topic``, type
``platform.cmd_vel_type``) and the goal topic, subscribes to odometry and to the obstacle/stop
signal, and waits for the first odometry message. Topic names and message types come from
``PlatformConfig``. ``drive_to`` then either

- ``drive_mode = "cmd_vel"``: closes the loop itself, publishing a Twist every control period from
  ``EdgeController`` on the odometry it receives, or
- ``drive_mode = "goal"``: publishes the goal as a PoseStamped and waits for odometry to arrive.

A link that drops during a drive (socket closed, odometry silent) halts the base as below; the
drive then reconnects with back-off (``RECONNECT_FIRST_S`` doubling to ``RECONNECT_MAX_S``) and
drives on to its goal, for up to ``platform.link_outage_s``; only a link that stays gone fails it.

On waypoint-following actions an obstacle signal stops the base (zero Twist, or a goal at the
current pose) until it clears. A watchdog halts the base when the link drops: when no odometry
arrives for ``platform.watchdog_s`` or the socket closes, the link is LOST, a zero Twist is sent if
the socket still takes it, and every drive ends with DeviceError. (On the robot, the base's own
cmd_vel timeout halts it when our Twists stop; the emulator models that too.)
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from enum import StrEnum
from typing import Any

import websockets
from websockets.asyncio.client import ClientConnection, connect

from harvestbot.config.models import PlatformConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError, DeviceTimeout
from harvestbot.core.types import BasePose
from harvestbot.drivers.platform import messages as m
from harvestbot.drivers.platform.controller import EdgeController

log = logging.getLogger(__name__)

ACTIONS = ("forward", "sideways", "reverse", "free", "dock")
WAYPOINT_ACTIONS = ("forward", "sideways", "reverse", "dock")
#: A watchdog check that slept this many control periods or more is skipped (a stalled loop).
OVERSLEPT_PERIODS = 4
#: How long ``close`` waits for the socket's closing handshake (real seconds).
CLOSE_TIMEOUT_S = 1.0


class LinkState(StrEnum):
    """The websocket link to rosbridge."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    LOST = "lost"  # watchdog tripped or socket closed under us
    CLOSED = "closed"  # closed by us


#: A lost link is reopened after this pause, doubled each time up to the cap.
RECONNECT_FIRST_S = 0.25
RECONNECT_MAX_S = 2.0


class RosbridgePlatform:
    """``harvestbot.devices.Platform`` over rosbridge v2."""

    def __init__(self, config: PlatformConfig, clock: Clock, *, url: str | None = None) -> None:
        self.config = config
        self.clock = clock
        self.url = url or config.rosbridge_url
        self.state = LinkState.DISCONNECTED
        self._ws: ClientConnection | None = None
        self._pose: BasePose | None = None
        self._last_odom_s = -math.inf
        self._obstacle = False
        self._link_error: DeviceError | None = None
        self._statuses: list[dict[str, Any]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._first_odom = asyncio.Event()
        self._send_lock = asyncio.Lock()
        self._driving = False
        self._stop_requested = False
        self.link_losses = 0  # links lost during a drive and ridden out (or not)
        self.reconnects = 0

    # -- lifecycle -------------------------------------------------------------------------
    async def connect(self) -> None:
        """Open the link, advertise and subscribe, and wait for the first odometry."""
        c = self.config
        self.state = LinkState.CONNECTING
        try:
            self._ws = await asyncio.wait_for(
                connect(self.url, open_timeout=c.connect_timeout_s, ping_interval=None),
                c.connect_timeout_s,
            )
        except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as e:
            self.state = LinkState.DISCONNECTED
            raise DeviceError("base", f"cannot reach rosbridge at {self.url}: {e}") from None
        await self._send(m.advertise(c.cmd_vel_topic, c.cmd_vel_type))
        await self._send(m.advertise(c.goal_topic, c.goal_type))
        await self._send(m.subscribe(c.odom_topic, c.odom_type))
        await self._send(m.subscribe(c.obstacle_topic, c.obstacle_type))
        self.state = LinkState.CONNECTED
        self._tasks = [
            asyncio.create_task(self._reader(), name="platform.rosbridge.reader"),
            asyncio.create_task(self._watchdog(), name="platform.rosbridge.watchdog"),
        ]
        deadline = self.clock.now() + c.connect_timeout_s
        while not self._first_odom.is_set():
            if self._statuses and self._statuses[-1].get("level") == "error":
                msg = self._statuses[-1].get("msg")
                await self.close()
                raise DeviceError("base", f"rosbridge refused the set-up: {msg}")
            if self.clock.now() > deadline or self.state is not LinkState.CONNECTED:
                await self.close()
                raise DeviceTimeout(
                    "base",
                    f"no odometry on {c.odom_topic} within {c.connect_timeout_s:g} s "
                    "(platform.connect_timeout_s)",
                )
            await self.clock.sleep(c.control_period_s)

    async def close(self) -> None:
        """Halt the base, unsubscribe and close the link."""
        if self._ws is not None and self.state is LinkState.CONNECTED:
            with contextlib.suppress(DeviceError):
                await self._send(m.publish(self.config.cmd_vel_topic, m.twist(0.0, 0.0, 0.0)))
                for topic in (self.config.odom_topic, self.config.obstacle_topic):
                    await self._send(m.unsubscribe(topic))
                for topic in (self.config.cmd_vel_topic, self.config.goal_topic):
                    await self._send(m.unadvertise(topic))
        self.state = LinkState.CLOSED
        await self._drop_link()

    async def _drop_link(self) -> None:
        """End the reader and watchdog and close the socket (whatever state it is in)."""
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        if self._ws is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._ws.close(), CLOSE_TIMEOUT_S)
            self._ws = None

    async def __aenter__(self) -> RosbridgePlatform:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- Platform --------------------------------------------------------------------------
    def pose(self) -> BasePose:
        """The latest odometry pose; DeviceError before the first message."""
        if self._pose is None:
            raise DeviceError("base", "no odometry received yet (connect first)")
        return self._pose

    @property
    def obstacle(self) -> bool:
        """The latest value of the obstacle/stop topic."""
        return self._obstacle

    @property
    def statuses(self) -> list[dict[str, Any]]:
        """``status`` frames rosbridge sent (warnings and errors)."""
        return list(self._statuses)

    async def drive_to(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        """Drive to ``goal``; see the module docstring."""
        if action not in ACTIONS:
            raise DeviceError("base", f"unknown action {action!r} (expected {', '.join(ACTIONS)})")
        if not 0 < speed_m_s <= 5:
            raise DeviceError("base", f"speed {speed_m_s} m/s out of range (0, 5]")
        if self._driving:
            raise DeviceError("base", "already driving (one drive_to at a time)")
        self._check_link()
        self._driving = True
        self._stop_requested = False
        try:
            await self._drive_through_outages(goal, action, speed_m_s)
        finally:
            self._driving = False
            # Cancelled, failed or done: the base halts (best effort if the link is gone).
            with contextlib.suppress(DeviceError):
                await self._halt()

    async def stop(self) -> None:
        """Halt now: a zero Twist (and, in goal mode, a goal at the current pose); a
        ``drive_to`` in progress ends with DeviceError."""
        self._stop_requested = True
        self._check_link()
        await self._halt()

    def fault_counters(self) -> dict[tuple[str, str], int]:
        """What the link rode out, for the controller's incidents (``control.fault_watch``)."""
        return {("base", "link_lost"): self.link_losses, ("base", "reconnects"): self.reconnects}

    # -- internals -------------------------------------------------------------------------
    async def _drive_through_outages(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        lost_at: float | None = None
        pause = RECONNECT_FIRST_S
        while True:
            try:
                if self.state is not LinkState.CONNECTED:
                    await self._reopen()
                    lost_at, pause = None, RECONNECT_FIRST_S
                if self.config.drive_mode == "goal":
                    await self._drive_by_goal(goal, action)
                else:
                    await self._drive_by_velocity(goal, action, speed_m_s)
                return
            except DeviceError as e:
                outage = self.config.link_outage_s
                if self._stop_requested or self.state not in (
                    LinkState.LOST,
                    LinkState.DISCONNECTED,
                ):
                    raise
                now = self.clock.now()
                if lost_at is None:
                    lost_at = now
                    self.link_losses += 1
                    log.warning("base: %s; reconnecting for up to %g s", e.reason, outage)
                if now - lost_at + pause > outage:
                    if outage == 0:
                        raise
                    raise DeviceError(
                        "base",
                        f"{e.reason}; not back within {outage:g} s (platform.link_outage_s)",
                    ) from None
                await self.clock.sleep(pause)
                pause = min(pause * 2, RECONNECT_MAX_S)

    async def _reopen(self) -> None:
        """Drop what is left of a lost link and connect again (DeviceError if that fails)."""
        await self._drop_link()
        self._link_error = None
        self._first_odom.clear()
        try:
            await self.connect()
        except DeviceError:
            self.state = LinkState.DISCONNECTED  # connect() closed it: still to be reopened
            raise
        self.reconnects += 1
        log.warning("base: rosbridge link back")

    async def _drive_by_velocity(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        ctl = EdgeController(self.config, goal, action, speed_m_s)
        dt = self.config.control_period_s
        while True:
            self._check_running()
            blocked = self._obstacle and action in WAYPOINT_ACTIONS
            cmd = ctl.step(self.pose(), dt, blocked)
            if cmd is None:
                return
            await self._send(m.publish(self.config.cmd_vel_topic, m.twist(*cmd)))
            await self.clock.sleep(dt)

    async def _drive_by_goal(self, goal: BasePose, action: str) -> None:
        c = self.config
        holding = False
        await self._send(m.publish(c.goal_topic, m.pose_stamped(goal, self.clock.now())))
        while True:
            self._check_running()
            p = self.pose()
            if math.hypot(goal.x_m - p.x_m, goal.y_m - p.y_m) <= c.goal_tolerance_m:
                return
            blocked = self._obstacle and action in WAYPOINT_ACTIONS
            if blocked and not holding:
                await self._send(m.publish(c.goal_topic, m.pose_stamped(p, self.clock.now())))
                holding = True
            elif holding and not blocked:
                await self._send(m.publish(c.goal_topic, m.pose_stamped(goal, self.clock.now())))
                holding = False
            await self.clock.sleep(c.control_period_s)

    async def _halt(self) -> None:
        c = self.config
        await self._send(m.publish(c.cmd_vel_topic, m.twist(0.0, 0.0, 0.0)))
        if c.drive_mode == "goal" and self._pose is not None:
            await self._send(m.publish(c.goal_topic, m.pose_stamped(self._pose, self.clock.now())))

    def _check_running(self) -> None:
        if self._stop_requested:
            raise DeviceError("base", "stopped while driving (stop() was called)")
        self._check_link()

    def _check_link(self) -> None:
        if self.state is LinkState.CONNECTED:
            return
        if self._link_error is not None:
            raise self._link_error
        raise DeviceError("base", f"rosbridge link is {self.state.value}")

    async def _send(self, frame: dict[str, Any]) -> None:
        ws = self._ws
        if ws is None:
            raise DeviceError("base", "rosbridge link is not open")
        try:
            async with self._send_lock:
                await ws.send(m.encode(frame))
        except websockets.exceptions.ConnectionClosed as e:
            self._lose(f"rosbridge closed the link ({e})")
            raise self._link_error or DeviceError("base", "link lost") from None

    def _lose(self, reason: str) -> None:
        if self.state is LinkState.CONNECTED:
            self.state = LinkState.LOST
            self._link_error = DeviceError("base", f"link to rosbridge lost: {reason}")
            log.warning("base: %s", reason)

    async def _reader(self) -> None:
        ws = self._ws
        assert ws is not None
        c = self.config
        try:
            async for text in ws:
                try:
                    frame = m.decode(text)
                    op = frame["op"]
                    if op == "publish" and frame.get("topic") == c.odom_topic:
                        self._pose = m.parse_pose(frame.get("msg", {}))
                        self._last_odom_s = self.clock.now()
                        self._first_odom.set()
                    elif op == "publish" and frame.get("topic") == c.obstacle_topic:
                        self._obstacle = m.parse_bool(frame.get("msg", {}))
                    elif op == "status":
                        self._statuses.append(frame)
                        log.warning("rosbridge %s: %s", frame.get("level"), frame.get("msg"))
                except DeviceError as e:
                    log.warning("%s", e)  # one bad frame does not end the link
        except websockets.exceptions.ConnectionClosed as e:
            self._lose(f"socket closed ({e})")
            return
        self._lose("socket closed by rosbridge")

    async def _watchdog(self) -> None:
        c = self.config
        while self.state is LinkState.CONNECTED:
            t0 = self.clock.now()
            await self.clock.sleep(c.control_period_s)
            if self.clock.now() - t0 > OVERSLEPT_PERIODS * c.control_period_s:
                # Our own loop stalled, not necessarily the link: let the reader catch up on
                # what arrived meanwhile before judging the link.
                continue
            silent_s = self.clock.now() - self._last_odom_s
            if self._first_odom.is_set() and silent_s > c.watchdog_s:
                self._lose(
                    f"no odometry for {silent_s:.2f} s (platform.watchdog_s {c.watchdog_s:g})"
                )
        # Halt on the way out of a lost link if the socket still takes frames.
        if self.state is LinkState.LOST and self._ws is not None:
            with contextlib.suppress(Exception):
                async with self._send_lock:
                    await self._ws.send(
                        m.encode(m.publish(c.cmd_vel_topic, m.twist(0.0, 0.0, 0.0)))
                    )
