"""An emulator of the robot's rosbridge endpoint: a websocket server speaking rosbridge v2 with a
simulated Thorvald (``SimBase``) behind it, so the real driver is what the tests exercise.

It accepts ``advertise``/``unadvertise``/``subscribe``/``unsubscribe``/``publish`` frames and
answers problems with ``status`` frames as rosbridge does (unknown op, a known topic with the
wrong type, publishing before advertising). Behind it:

- a Twist on ``cmd_vel_topic`` sets the body velocity; like the base's cmd_vel timeout, the base
  halts when no Twist has come for ``platform.watchdog_s`` (so a dropped link stops it);
- a PoseStamped on ``goal_topic`` starts a drive to it (the base's own planner: ``SimBase`` free
  navigation, which goes round obstacles); a new Twist or goal replaces it;
- every control period it publishes nav_msgs/Odometry on ``odom_topic`` and std_msgs/Bool on
  ``obstacle_topic`` to subscribers;
- a client that disconnects has its goal cancelled and the base halted.

Test controls: ``inject_obstacle``/``remove_obstacle`` (on the base), ``pause_odometry`` (the link
goes silent while the socket stays open) and ``drop_clients`` (the socket closes under the driver).
``received`` keeps every frame received, as a wire transcript.

Not modelled: rosbridge fragmentation, compression, services, actions, authentication.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from typing import Any

import websockets
from websockets.asyncio.server import Server, ServerConnection, serve

from harvestbot.config.models import PlatformConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import DeviceError
from harvestbot.core.types import BasePose
from harvestbot.drivers.platform import messages as m
from harvestbot.sim.base import MAX_STEP_S, SimBase


class RosbridgeEmulator:
    """A rosbridge v2 server in front of a simulated base."""

    def __init__(
        self,
        config: PlatformConfig,
        clock: Clock,
        start: BasePose | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        self.config = config
        self.clock = clock
        self.base = SimBase(config, clock, start)
        self.host, self.port = host, port
        self.received: list[dict[str, Any]] = []
        self.odometry_paused = False
        self._server: Server | None = None
        self._clients: dict[ServerConnection, dict[str, set[str]]] = {}
        self._goal_task: asyncio.Task[None] | None = None
        self._last_cmd_s = -math.inf
        self._twist = (0.0, 0.0, 0.0)
        self._loop_task: asyncio.Task[None] | None = None
        self._types = {
            config.cmd_vel_topic: config.cmd_vel_type,
            config.goal_topic: config.goal_type,
            config.odom_topic: config.odom_type,
            config.obstacle_topic: config.obstacle_type,
        }

    @property
    def url(self) -> str:
        """``ws://host:port`` once started."""
        return f"ws://{self.host}:{self.port}"

    async def start(self) -> None:
        """Listen (port 0 picks a free one) and start the base's control loop."""
        self._server = await serve(
            self._handle, self.host, self.port, ping_interval=None, compression=None
        )
        self.port = self._server.sockets[0].getsockname()[1]
        self._loop_task = asyncio.create_task(self._run(), name="rosbridge_emulator.loop")

    async def close(self) -> None:
        """Stop serving and halt the base."""
        if self._loop_task is not None:
            self._loop_task.cancel()
            await asyncio.gather(self._loop_task, return_exceptions=True)
            self._loop_task = None
        await self._cancel_goal()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        self.base.command_velocity(0.0, 0.0, 0.0)

    async def __aenter__(self) -> RosbridgeEmulator:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- test controls ---------------------------------------------------------------------
    def inject_obstacle(self, x_m: float, y_m: float, radius_m: float = 0.3) -> int:
        """An obstacle in the world (the base's scanner reports it on the obstacle topic)."""
        return self.base.inject_obstacle(x_m, y_m, radius_m)

    def remove_obstacle(self, obstacle_id: int) -> None:
        """Take an obstacle away."""
        self.base.remove_obstacle(obstacle_id)

    def pause_odometry(self, paused: bool = True) -> None:
        """Stop (or resume) publishing: the link goes silent without closing."""
        self.odometry_paused = paused

    async def drop_clients(self) -> None:
        """Close every client socket abruptly (the link drops)."""
        for ws in list(self._clients):
            with contextlib.suppress(Exception):
                await ws.close(code=1011, reason="link dropped by the emulator")

    # -- server ----------------------------------------------------------------------------
    async def _handle(self, ws: ServerConnection) -> None:
        self._clients[ws] = {"subs": set(), "ads": set()}
        try:
            async for text in ws:
                try:
                    frame = m.decode(text)
                except DeviceError as e:
                    await self._reply(ws, m.status("error", str(e)))
                    continue
                self.received.append(frame)
                await self._dispatch(ws, frame)
        except websockets.exceptions.ConnectionClosed:
            pass
        finally:
            del self._clients[ws]
            # rosbridge drops a client's topics; the base halts without its commander.
            await self._cancel_goal()
            self._twist = (0.0, 0.0, 0.0)
            self.base.command_velocity(0.0, 0.0, 0.0)

    async def _dispatch(self, ws: ServerConnection, frame: dict[str, Any]) -> None:
        op, topic, fid = frame["op"], frame.get("topic"), frame.get("id")
        state = self._clients[ws]
        if op in ("advertise", "subscribe"):
            wanted = self._types.get(str(topic))
            if wanted is not None and frame.get("type") not in (None, wanted):
                await self._reply(
                    ws,
                    m.status(
                        "error",
                        f"{op} {topic}: type {frame.get('type')} does not match {wanted}",
                        fid,
                    ),
                )
                return
            state["ads" if op == "advertise" else "subs"].add(str(topic))
        elif op in ("unadvertise", "unsubscribe"):
            state["ads" if op == "unadvertise" else "subs"].discard(str(topic))
        elif op == "publish":
            if topic not in state["ads"]:
                await self._reply(ws, m.status("error", f"publish to {topic} before advertise"))
                return
            await self._on_publish(str(topic), frame.get("msg") or {})
        else:
            await self._reply(ws, m.status("error", f"unknown op {op!r}", fid))

    async def _on_publish(self, topic: str, msg: dict[str, Any]) -> None:
        try:
            if topic == self.config.cmd_vel_topic:
                await self._cancel_goal()
                self._twist = m.parse_twist(msg)
                self._last_cmd_s = self.clock.now()
                self.base.command_velocity(*self._twist)
            elif topic == self.config.goal_topic:
                goal = m.parse_pose(msg)
                await self._cancel_goal()
                self._goal_task = asyncio.create_task(
                    self._drive_goal(goal), name="rosbridge_emulator.goal"
                )
        except DeviceError:
            pass  # rosbridge would log a conversion error; the base ignores the message

    async def _drive_goal(self, goal: BasePose) -> None:
        with contextlib.suppress(DeviceError):
            await self.base.drive_to(goal, "free", self.config.free_speed_m_s)

    async def _cancel_goal(self) -> None:
        task, self._goal_task = self._goal_task, None
        if task is not None and not task.done():
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def _reply(self, ws: ServerConnection, frame: dict[str, Any]) -> None:
        with contextlib.suppress(websockets.exceptions.ConnectionClosed):
            await ws.send(m.encode(frame))

    async def _run(self) -> None:
        c = self.config
        last = self.clock.now()
        while True:
            await self.clock.sleep(c.control_period_s)
            now = self.clock.now()
            dt, last = min(MAX_STEP_S, now - last), now  # what really passed on the clock
            goal_active = self._goal_task is not None and not self._goal_task.done()
            if not goal_active:
                if self.clock.now() - self._last_cmd_s > c.watchdog_s:
                    # The base's cmd_vel timeout: no fresh Twist, no motion.
                    self._twist = (0.0, 0.0, 0.0)
                    self.base.command_velocity(0.0, 0.0, 0.0)
                self.base.integrate(dt)
            if self.odometry_paused:
                continue
            vx, vy, wz = self._twist if not goal_active else (self.base.speed_m_s, 0.0, 0.0)
            odom = m.publish(c.odom_topic, m.odometry(self.base.pose(), vx, vy, wz, now))
            flag = m.publish(c.obstacle_topic, {"data": self.base.obstacle})
            for ws, state in list(self._clients.items()):
                if c.odom_topic in state["subs"]:
                    await self._reply(ws, odom)
                if c.obstacle_topic in state["subs"]:
                    await self._reply(ws, flag)
