"""``harvestbot run``: the robot. ``--sim`` runs the simulated polytunnel (the embedded default:
the paper's tunnel with generated rows); without it the real drivers are built from the config.

Headless (``--headless``) prints progress and a final summary; otherwise the operator console is
served and its address printed. SIGINT/SIGTERM stop the run safely and the summary is written.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time
from collections.abc import AsyncIterator
from typing import Any

from harvestbot.cli._common import add_config_option, add_json_option, config_from_args, print_json
from harvestbot.config.models import RobotConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.core.errors import ConfigurationError
from harvestbot.records import HarvestStore, format_summary, summarise
from harvestbot.state import ACTIVE_STATES, Event

#: Real seconds between the headless progress lines on stderr.
PROGRESS_PERIOD_S = 5.0


def register(sub: Any) -> None:
    """Add the ``run`` command."""
    p = sub.add_parser("run", help="run the robot (--sim: the simulated polytunnel)")
    p.add_argument(
        "--sim",
        nargs="?",
        const="",
        default=None,
        metavar="SCENE_OR_ROW_OR_FARM",
        help="simulate; optionally a scene, row or farm file (default: paper tunnel)",
    )
    add_config_option(p)
    p.add_argument("--arms", type=int, choices=(1, 2), default=None)
    p.add_argument("--order", choices=("paper", "optimal"), default=None)
    p.add_argument("--headless", action="store_true", help="no console: autonomous mode")
    p.add_argument(
        "--speed",
        default="10",
        metavar="K|max",
        help="simulated speed cap (default 10x real time); max: as fast as the machine allows",
    )
    p.add_argument(
        "--direct",
        action="store_true",
        help="simulated devices without the wire emulators (fast evaluation path)",
    )
    p.add_argument("--db", default=None, metavar="PATH", help="harvest records (SQLite)")
    p.add_argument("--resume", action="store_true", help="continue the last unfinished run")
    p.add_argument("--record", default=None, metavar="RUN.mcap", help="record to MCAP (Foxglove)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--max-areas", type=int, default=None, help="stop after N image areas")
    p.add_argument(
        "--inject",
        default=None,
        metavar="PLAN",
        help="simulation: faults KIND[:ARG]@AREA,... (e.g. camera-stall:3@1,gripper-reset:1@0;"
        " docs/harvest.md lists the kinds)",
    )
    p.add_argument("--host", default=None, help="console address (default from config)")
    p.add_argument("--port", type=int, default=None, help="console port (default from config)")
    p.add_argument("--token-file", default=None, help="operator token file for the console")
    add_json_option(p)
    p.set_defaults(handler=_run)


def _speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigurationError("expected a number > 0 or 'max'", key="--speed") from None
    if not 0 < value <= 10_000:
        raise ConfigurationError("expected a number in (0, 10000] or 'max'", key="--speed")
    return value


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    # The operator token is read (and checked) before any device moves or any world is built.
    serve = None if args.headless else _console_server(config, args)
    if args.sim is None:
        from harvestbot.hardware import run_real

        return asyncio.run(run_real(config, args, serve))
    return asyncio.run(_run_sim(config, args, serve))


async def _run_sim(config: RobotConfig, args: argparse.Namespace, serve: Any) -> int:
    from harvestbot.app import SimOptions, simulated_robot
    from harvestbot.sim.farm import load_farm, paper_farm

    speed = _speed(args.speed)
    plan = _fault_plan(args)
    farm = load_farm(args.sim, config) if args.sim else paper_farm(config, args.seed)
    db = args.db or config.records.db_path
    settings = HarvestSettings.from_config(config, arms=args.arms, order=args.order)
    options = SimOptions(
        seed=args.seed,
        speed=speed,
        wire=not args.direct,
        db_path=db,
        resume=args.resume,
        autostart=args.headless,
        settings=settings,
        max_areas=args.max_areas,
        record=args.record,
    )
    say = _printer(args.json)
    say(
        f"simulating {farm.name}: {len(farm.row_ids)} row(s), {farm.ripe_berries()} ripe "
        f"berries, {settings.arms} arm(s), {'direct devices' if args.direct else 'wire emulators'}"
        f", speed {args.speed}, records {db}"
    )
    t0 = time.monotonic()
    async with simulated_robot(config, farm, options) as rig:
        coordinator = rig.coordinator
        if args.resume:
            offer = coordinator.resumable()
            say(f"resuming {offer}" if offer else f"nothing to resume in {db}: a new run")
        if not args.json:
            rig.events.add_listener(_progress)
        _stop_on_signals(coordinator)
        if plan is not None:
            coordinator.options.hooks.append(
                plan.hook(
                    rig.clock,
                    camera=rig.camera,
                    can=rig.extras.get("can"),
                    links=rig.extras.get("links"),  # type: ignore[arg-type]
                )
            )
        ticker = asyncio.create_task(_progress_lines(coordinator), name="progress-line")
        serving: Any = contextlib.nullcontext()
        if serve is not None:
            from harvestbot.sim.scene_view import world_view

            serving = serve(coordinator, rig.clock, rig.farm.map, lambda: world_view(rig.world))
        async with serving:
            try:
                await coordinator.run()
            finally:
                ticker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await ticker
                if plan is not None:
                    await plan.cancel()
        sim_s = rig.clock.now()
        run_id = coordinator.run_id
    real_s = time.monotonic() - t0
    store = HarvestStore(db)
    try:
        summary = summarise(store, run_id)
    finally:
        store.close()
    if run_id is not None:
        say(f"run {run_id} in {db}:")
    summary.update(
        simulated_s=round(sim_s, 1),
        real_s=round(real_s, 1),
        speedup=round(sim_s / real_s, 1) if real_s > 0 else None,
        state=coordinator.tracker.run_state.value,
        message=coordinator.tracker.message,
    )
    if "recording" in rig.extras:
        summary["recording"] = rig.extras["recording"].stats.as_dict()  # type: ignore[attr-defined]
    if args.json:
        print_json(summary)
    else:
        print(format_summary(summary))
        print(
            f"run {summary['state']}{': ' + summary['message'] if summary['message'] else ''}; "
            f"{sim_s:.0f} s simulated in {real_s:.1f} s ({summary['speedup']}x real time)"
        )
        if "recording" in summary:
            r = summary["recording"]
            print(
                f"recorded {r['total_messages']} messages ({r['bytes'] / 1e6:.1f} MB) to "
                f"{r['path']}; dropped {sum(r['dropped'].values())}"
            )
    return 0 if summary["state"] in ("completed", "stopped") else 1


def _fault_plan(args: argparse.Namespace) -> Any:
    """The ``--inject`` plan, checked before anything starts (None without one)."""
    if args.inject is None:
        return None
    from harvestbot.sim.fault_plan import WIRE_KINDS, FaultPlan

    plan = FaultPlan.parse(args.inject)
    wire_only = sorted({f.kind for f in plan.faults} & WIRE_KINDS)
    if args.direct and wire_only:
        raise ConfigurationError(
            f"{', '.join(wire_only)} need(s) the wire emulators: drop --direct", key="--inject"
        )
    return plan


def _console_server(config: RobotConfig, args: argparse.Namespace) -> Any:
    """The operator console for ``run`` without ``--headless``, real robot or simulated: a
    function of (coordinator, clock, map, scene source or None) giving an async context in which
    the console serves it. The token is loaded now, so a missing or weak one stops the command
    before anything starts."""
    from web.auth import load_token

    console_cfg = config.console.model_copy(
        update={k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    )
    token = load_token(console_cfg, token_file=args.token_file)
    say = _printer(args.json)
    db = args.db or config.records.db_path  # the yield strip reads the run's records

    @contextlib.asynccontextmanager
    async def serve(
        coordinator: Any, clock: Any, tmap: Any, scene_source: Any = None
    ) -> AsyncIterator[None]:
        from harvestbot.link import ControllerLink, running
        from web.console import Console
        from web.yield_panel import YieldPanel

        link = ControllerLink(coordinator, clock, tmap, scene_source)
        console = Console(
            link, console_cfg, token=token, panels=[lambda server: YieldPanel(server, db)]
        )
        async with running(link):
            console.start()
            say(f"console: http://{console_cfg.host}:{console.port} (press start; Ctrl-C stops)")
            try:
                yield
            finally:
                console.stop()

    return serve


def _stop_on_signals(coordinator: Any) -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, coordinator.request_shutdown, f"stopped by {sig.name}")


def _printer(quiet: bool) -> Any:
    def say(text: str) -> None:
        if not quiet:
            print(text, flush=True)
        else:
            print(text, file=sys.stderr, flush=True)

    return say


async def _progress_lines(coordinator: Any) -> None:
    """Every PROGRESS_PERIOD_S of real time while a run is active: where the tour is and what is
    left, one line on stderr (the console's progress panel in words)."""
    last = ""
    while True:
        await asyncio.sleep(PROGRESS_PERIOD_S)
        snap = coordinator.snapshot()
        if snap.progress is None or snap.run_state not in ACTIVE_STATES:
            continue
        line = f"progress: {snap.progress.line()}"
        if line != last:
            print(line, file=sys.stderr, flush=True)
            last = line


def _progress(event: Event) -> None:
    # The event log also logs every event (logger ``harvestbot``), and the CLI shows warnings and
    # errors on stderr: printing them here too made each appear twice. Info events are only here.
    if event.level.value != "info" or event.source == "commands":
        return
    print(
        f"[{event.time_s:8.1f} s] {event.level.value:7s} {event.source}: {event.message}",
        flush=True,
    )
