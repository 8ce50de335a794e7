"""``harvestbot bench harvest``: the whole simulated harvest, timed (issue 7's targets).

1. **Direct devices at --speed max**: the paper's tunnel (four 12 m rows, ~220 ripe berries per
   seed) harvested ``--tunnels`` times one after another in one process, each with a different
   seed, so the robot meets more than 1,000 ripe berries. Reported per tunnel: simulated seconds
   over real seconds (and over this process's CPU seconds, which a shared machine distorts less),
   berries picked, attempts, the rail's smallest gap and safety violations; and for the whole
   series the peak RSS and the RSS over time (memory must stay flat, not grow with berries).
2. **Wire emulators**: the same tunnel with the real CAN and serial drivers against the drive
   and gripper emulators on the simulation's VirtualClock paced at ``--wire-speed``: the
   achieved speed factor (simulated / real seconds: below the pace when the machine cannot keep
   up, because simulated time then waits for it), whether the run held together, and how late
   the event loop ran in real time (no longer a fault: the wire's heartbeat timeouts are
   simulated time too).

``--profile N`` adds a cProfile of one direct tunnel (a separate run: profiling slows it) and
lists the N functions with the most own time.

Targets: >= 100x real time with direct devices, >= 20x with the wire emulators, zero safety
violations, every attempt recorded, flat memory.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import gc
import io
import logging
import os
import pstats
import resource
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from harvestbot.cli._common import add_config_option, config_from_args
from harvestbot.config import RobotConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.control.rail_guard import rail_gap_mm
from harvestbot.core.types import ArmId

#: Run states of a wire run that held together (stopped: after --wire-areas image areas).
HELD_TOGETHER = ("completed", "stopped")
HELP = "the simulated harvest: speed over real time (direct and wire), safety, memory"

#: Targets of issue 7.
DIRECT_TARGET_X = 100.0
WIRE_TARGET_X = 20.0
#: Empty punnets on the station: a tunnel fills ~15 (the paper's punnet transport system restocks
#: the station; the default config's 8 run out after ~80 berries and end the run).
STATION_PUNNETS = 100
#: Real seconds between two RSS samples.
RSS_PERIOD_S = 0.5
#: Real seconds between two event-loop lag probes in the wire run.
LAG_PROBE_S = 0.01
#: The loop runs late when a probe oversleeps by more than this (s).
LATE_S = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: how many tunnels, the seed, the wire run's speed, profiling."""
    add_config_option(parser)
    parser.add_argument("--seed", type=int, default=1, help="seed of the first tunnel")
    parser.add_argument(
        "--tunnels",
        type=int,
        default=5,
        help="paper tunnels harvested in a row with direct devices (default 5: ~1,090 ripe)",
    )
    parser.add_argument(
        "--wire-speed", type=float, default=WIRE_TARGET_X, help="wire run speed-up (default 20)"
    )
    parser.add_argument(
        "--wire-areas",
        type=int,
        default=None,
        help="stop the wire run after N image areas (default: the whole tunnel)",
    )
    parser.add_argument(
        "--punnets",
        type=int,
        default=STATION_PUNNETS,
        help=f"empty punnets on the station (default {STATION_PUNNETS})",
    )
    parser.add_argument(
        "--wire-heartbeat-timeout",
        type=float,
        default=None,
        metavar="S",
        help="CAN heartbeat timeout (simulated s) for the wire run (default: the config's)",
    )
    parser.add_argument("--no-wire", action="store_true", help="skip the wire run")
    parser.add_argument(
        "--record",
        action="store_true",
        help="recording's cost: one direct tunnel with and without --record (MCAP), twice each",
    )
    parser.add_argument(
        "--profile", type=int, default=0, metavar="N", help="profile a direct tunnel: top N"
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure; returns the figures."""
    config = _with_punnets(config_from_args(args), args.punnets)
    # The event log's warnings (a berry not sensed, ...) are part of a harvest, not of the bench.
    logging.getLogger("harvestbot").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory(prefix="harvestbot-bench-") as tmp:
        result: dict[str, Any] = {"conditions": _conditions()}
        result["conditions"]["station_punnets"] = args.punnets
        result["direct"] = _direct_series(config, args.seed, args.tunnels, Path(tmp))
        if not args.no_wire:
            wire_config = config
            if args.wire_heartbeat_timeout is not None:
                can = config.can.model_copy(
                    update={"heartbeat_timeout_s": args.wire_heartbeat_timeout}
                )
                wire_config = config.model_copy(update={"can": can})
            result["wire"] = asyncio.run(
                _wire_run(wire_config, args.seed, args.wire_speed, args.wire_areas, Path(tmp))
            )
        if args.record:
            result["recording"] = _recording_cost(config, args.seed, Path(tmp))
        if args.profile:
            result["profile"] = _profile(config, args.seed, args.profile, Path(tmp))
        result["conditions"]["loadavg_after"] = _loadavg()
    return result


def _with_punnets(config: RobotConfig, punnets: int) -> RobotConfig:
    station = config.punnet_station.model_copy(update={"capacity_punnets": punnets})
    return config.model_copy(update={"punnet_station": station})


# --- conditions -----------------------------------------------------------------------------------


def _loadavg() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def _conditions() -> dict[str, Any]:
    return {"cpu_count": os.cpu_count(), "loadavg_before": _loadavg()}


def _rss_mb() -> float:
    """Current resident set size (MB) from /proc; the peak from getrusage when /proc is absent."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return _peak_rss_mb()


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KB on Linux


class _RssSampler:
    """A thread sampling RSS every RSS_PERIOD_S with the berries picked so far."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, int, float]] = []  # (real s, picked so far, RSS MB)
        self.picked = 0
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._loop, name="rss-sampler", daemon=True)

    def __enter__(self) -> _RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _loop(self) -> None:
        while not self._stop.wait(RSS_PERIOD_S):
            self.samples.append(
                (round(time.perf_counter() - self._t0, 1), self.picked, round(_rss_mb(), 1))
            )


class _GapWatch:
    """The rail gap at every status: the smallest seen and how many were below the safety
    distance (running figures: a 1,000-berry series would otherwise keep every sample)."""

    def __init__(self, arms: dict[ArmId, Any], safety_mm: float) -> None:
        self.arms = arms
        self.safety_mm = safety_mm
        self.min_mm: float | None = None
        self.violations = 0

    def sample(self) -> None:
        gap = rail_gap_mm(self.arms)
        if gap is None:
            return
        if self.min_mm is None or gap < self.min_mm:
            self.min_mm = gap
        if gap < self.safety_mm:
            self.violations += 1


# --- one run --------------------------------------------------------------------------------------


async def _harvest(
    config: RobotConfig,
    seed: int,
    db: Path,
    *,
    wire: bool,
    speed: float | None,
    max_areas: int | None = None,
    on_pick: Any = None,
    record: Path | None = None,
) -> dict[str, Any]:
    """One simulated run of the paper's tunnel; its figures."""
    from harvestbot.app import SimOptions, simulated_robot
    from harvestbot.records import HarvestStore, summarise
    from harvestbot.sim.direct_arm import DirectRobot
    from harvestbot.sim.farm import paper_farm

    farm = paper_farm(config, seed)
    options = SimOptions(
        seed=seed,
        speed=speed,
        wire=wire,
        db_path=str(db),
        settings=HarvestSettings(arms=config.planning.arms),
        max_areas=max_areas,
        record=None if record is None else str(record),
    )
    lags: list[float] = []
    t0, cpu0 = time.perf_counter(), time.process_time()
    async with simulated_robot(config, farm, options) as rig:
        arms = rig.coordinator.devices.arms
        gaps = _GapWatch(arms, config.rail.safety_distance_mm)
        reports = 0
        sink = rig.coordinator.area.sink

        async def counting_sink(report: Any) -> None:
            nonlocal reports
            reports += 1
            await sink(report)
            if on_pick is not None:
                on_pick(rig.coordinator.tracker.counters().picked)

        rig.coordinator.area.sink = counting_sink

        async def sample_gaps() -> None:
            # Wire arms: at every status arm 1 publishes, as the rail guard checks.
            stream = arms[ArmId.ARM1].subscribe()
            try:
                async for _status in stream:
                    gaps.sample()
            finally:
                close = getattr(stream, "aclose", None)
                if close is not None:
                    await close()

        async def probe_lag() -> None:
            while True:
                start = time.perf_counter()
                await asyncio.sleep(LAG_PROBE_S)
                lags.append(time.perf_counter() - start - LAG_PROBE_S)

        tasks = []
        direct = rig.extras.get("robot")
        if isinstance(direct, DirectRobot):
            direct.tick_observers.append(gaps.sample)  # in the 40 Hz tick itself
        elif ArmId.ARM1 in arms:
            tasks.append(asyncio.create_task(sample_gaps(), name="bench-gaps"))
        if wire:
            tasks.append(asyncio.create_task(probe_lag(), name="bench-lag"))
        try:
            await rig.coordinator.run()
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        sim_s = rig.clock.now()
        tracker = rig.coordinator.tracker
        run_id = rig.coordinator.run_id
        state, message = tracker.run_state.value, tracker.message
        counted = tracker.counters()
        picked, attempts = counted.picked, counted.attempts
        ripe = farm.ripe_berries()
    real_s = time.perf_counter() - t0
    recording = rig.extras.get("recording")
    cpu_s = time.process_time() - cpu0
    store = HarvestStore(db)
    try:
        recorded = store.query(
            "SELECT COUNT(*) AS n FROM pick_attempts WHERE run_id = ?", (run_id,)
        )
        summary = summarise(store, run_id)
    finally:
        store.close()
    out: dict[str, Any] = {
        "seed": seed,
        "ripe_berries": ripe,
        "state": state,
        "message": message,
        "picked": picked,
        "attempts": attempts,
        "attempts_recorded": int(recorded[0]["n"]),
        "seconds_per_berry": summary["seconds_per_berry"],
        "first_attempt_rate": summary["first_attempt_rate"],
        "two_attempt_rate": summary["two_attempt_rate"],
        "simulated_s": round(sim_s, 1),
        "real_s": round(real_s, 2),
        "cpu_s": round(cpu_s, 2),
        "speedup_real": round(sim_s / real_s, 1),
        "speedup_cpu": round(sim_s / cpu_s, 1),
        "min_rail_gap_mm": None if gaps.min_mm is None else round(gaps.min_mm, 1),
        "safety_violations": gaps.violations,
        "rail_guard_tripped": "rail:" in message,
        "image_areas": summary["image_areas"],
    }
    if recording is not None:
        out["recording"] = recording.stats.as_dict()  # type: ignore[attr-defined]
    if wire and lags:
        lags.sort()
        out["loop_lag_ms"] = {
            "median": round(1000 * statistics.median(lags), 1),
            "p99": round(1000 * lags[int(0.99 * (len(lags) - 1))], 1),
            "max": round(1000 * lags[-1], 1),
            "late_probes": sum(1 for x in lags if x > LATE_S),
            "probes": len(lags),
        }
    return out


# --- the three parts ------------------------------------------------------------------------------


def _direct_series(config: RobotConfig, seed: int, tunnels: int, tmp: Path) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    rss_after: list[float] = []
    with _RssSampler() as rss:
        done = 0

        def on_pick(picked: int) -> None:
            rss.picked = done + picked

        for k in range(tunnels):
            r = asyncio.run(
                _harvest(
                    config, seed + k, tmp / "direct.sqlite", wire=False, speed=None, on_pick=on_pick
                )
            )
            done += r["picked"]
            rss.picked = done
            runs.append(r)
            gc.collect()  # what is still held, not garbage waiting for the collector
            rss_after.append(round(_rss_mb(), 1))
    sim = sum(r["simulated_s"] for r in runs)
    real = sum(r["real_s"] for r in runs)
    cpu = sum(r["cpu_s"] for r in runs)
    return {
        "tunnels": runs,
        "ripe_berries": sum(r["ripe_berries"] for r in runs),
        "picked": sum(r["picked"] for r in runs),
        "attempts": sum(r["attempts"] for r in runs),
        "attempts_recorded": sum(r["attempts_recorded"] for r in runs),
        "simulated_s": round(sim, 1),
        "real_s": round(real, 1),
        "speedup_real": round(sim / real, 1) if real else None,
        "speedup_cpu": round(sim / cpu, 1) if cpu else None,
        "safety_violations": sum(r["safety_violations"] for r in runs),
        "peak_rss_mb": round(_peak_rss_mb(), 1),
        "rss_after_each_tunnel_mb": rss_after,
        # The first two tunnels warm caches and allocator arenas (the second World is built while
        # the first one's memory is still fragmented); growth after that would be a leak.
        "rss_growth_after_second_mb": round(rss_after[-1] - rss_after[1], 1)
        if len(rss_after) > 2
        else None,
        "rss_samples": _thin(rss.samples, 40),
    }


def _recording_cost(config: RobotConfig, seed: int, tmp: Path) -> dict[str, Any]:
    """The same direct tunnel without and with a recording, alternated (a shared machine's load
    drifts), twice each; the cost is the loss of simulated seconds per real (and CPU) second."""
    plain, recorded = [], []
    for k in range(2):
        plain.append(
            asyncio.run(_harvest(config, seed, tmp / f"p{k}.sqlite", wire=False, speed=None))
        )
        mcap = tmp / f"run{k}.mcap"
        recorded.append(
            asyncio.run(
                _harvest(config, seed, tmp / f"r{k}.sqlite", wire=False, speed=None, record=mcap)
            )
        )

    def best(runs: list[dict[str, Any]], key: str) -> float:
        return max(float(r[key]) for r in runs)

    last = recorded[-1]
    rec = last["recording"]
    return {
        "speedup_real": {
            "plain": best(plain, "speedup_real"),
            "recorded": best(recorded, "speedup_real"),
        },
        "speedup_cpu": {
            "plain": best(plain, "speedup_cpu"),
            "recorded": best(recorded, "speedup_cpu"),
        },
        "cost_real_pct": round(
            100 * (1 - best(recorded, "speedup_real") / best(plain, "speedup_real")), 1
        ),
        "cost_cpu_pct": round(
            100 * (1 - best(recorded, "speedup_cpu") / best(plain, "speedup_cpu")), 1
        ),
        "image_areas": last["image_areas"],
        "frames": rec["messages"].get("/camera/color", 0),
        "messages": rec["total_messages"],
        "dropped": sum(rec["dropped"].values()),
        "file_mb": round(rec["bytes"] / 1e6, 1),
        "mb_per_image_area": round(rec["bytes"] / 1e6 / max(1, last["image_areas"]), 2),
        "writer_cpu_s": rec["writer_cpu_s"],
        "loadavg": _loadavg(),
    }


def _thin(samples: list[tuple[float, int, float]], n: int) -> list[tuple[float, int, float]]:
    if len(samples) <= n:
        return samples
    step = len(samples) / n
    return [samples[int(i * step)] for i in range(n)] + [samples[-1]]


async def _wire_run(
    config: RobotConfig, seed: int, speed: float, max_areas: int | None, tmp: Path
) -> dict[str, Any]:
    r = await _harvest(
        config, seed, tmp / "wire.sqlite", wire=True, speed=speed, max_areas=max_areas
    )
    r["clock_speed"] = speed
    r["heartbeat_timeout_s"] = config.can.heartbeat_timeout_s
    return r


def _profile(config: RobotConfig, seed: int, top: int, tmp: Path) -> dict[str, Any]:
    profiler = cProfile.Profile()
    profiler.enable()
    r = asyncio.run(_harvest(config, seed, tmp / "profile.sqlite", wire=False, speed=None))
    profiler.disable()
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text)
    stats.sort_stats("tottime").print_stats(top)
    rows = []
    for line in text.getvalue().splitlines():
        parts = line.split(None, 5)
        if len(parts) == 6 and parts[1].replace(".", "").isdigit():
            rows.append({"calls": parts[0], "own_s": float(parts[1]), "where": parts[5]})
    return {"run": {k: r[k] for k in ("simulated_s", "real_s", "cpu_s")}, "top_own_time": rows}


# --- report ---------------------------------------------------------------------------------------


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    c, d = result["conditions"], result["direct"]
    met = {True: "met", False: "NOT met"}
    lines = [
        f"harvest bench on {c['cpu_count']} CPUs, load average {c['loadavg_before']} before, "
        f"{c['loadavg_after']} after (a shared machine makes every figure pessimistic); "
        f"{c['station_punnets']} empty punnets on the station",
        f"direct devices, --speed max: {len(d['tunnels'])} paper tunnel(s), "
        f"{d['ripe_berries']} ripe berries, {d['picked']} picked in {d['attempts']} attempts "
        f"({d['attempts_recorded']} recorded)",
        f"  {d['simulated_s']} simulated s in {d['real_s']} real s: {d['speedup_real']}x real "
        f"time ({d['speedup_cpu']}x per CPU second; target {DIRECT_TARGET_X:.0f}x: "
        f"{met[(d['speedup_real'] or 0) >= DIRECT_TARGET_X]})",
        f"  safety violations {d['safety_violations']} (rail gap sampled at every 40 Hz "
        "status of arm 1)",
        f"  peak RSS {d['peak_rss_mb']} MB; RSS after each tunnel "
        f"{d['rss_after_each_tunnel_mb']} MB (growth after the second "
        f"{d['rss_growth_after_second_mb']} MB)",
    ]
    for r in d["tunnels"]:
        lines.append(
            f"    seed {r['seed']}: {r['state']}, {r['ripe_berries']} ripe, {r['picked']} picked, "
            f"{r['simulated_s']} s in {r['real_s']} s ({r['speedup_real']}x), min rail gap "
            f"{r['min_rail_gap_mm']} mm"
        )
    w = result.get("wire")
    if w is not None:
        lag = w.get("loop_lag_ms", {})
        lines += [
            f"wire emulators at clock speed {w['clock_speed']:g}: {w['state']}"
            + (f" ({w['message']})" if w["state"] != "completed" else ""),
            f"  {w['simulated_s']} simulated s in {w['real_s']} real s: achieved "
            f"{w['speedup_real']}x (target {WIRE_TARGET_X:.0f}x: "
            f"{met[w['clock_speed'] >= WIRE_TARGET_X and w['state'] in HELD_TOGETHER]}: the clock "
            "runs at its speed by construction, so what counts is that the run holds together); "
            f"{w['picked']} picked in {w['attempts']} attempts ({w['attempts_recorded']} recorded)",
            f"  simulated seconds per berry {w['seconds_per_berry']} (direct, same seed: "
            f"{d['tunnels'][0]['seconds_per_berry'] if d['tunnels'] else 'n/a'}): wire latency "
            "scaled by the clock shows here",
            f"  event loop lag: median {lag.get('median')} ms, p99 {lag.get('p99')} ms, max "
            f"{lag.get('max')} ms ({lag.get('late_probes')} of {lag.get('probes')} probes over "
            f"{LATE_S * 1000:.0f} ms; heartbeat timeout {w['heartbeat_timeout_s']} s); safety "
            f"violations {w['safety_violations']}",
        ]
    r = result.get("recording")
    if r is not None:
        lines.append(
            f"recording (--record, MCAP): {r['speedup_real']['recorded']}x real time against "
            f"{r['speedup_real']['plain']}x without, cost {r['cost_real_pct']} % (target <= 10 %, "
            f"{met[r['cost_real_pct'] <= 10]}); over CPU time {r['cost_cpu_pct']} % (the writer "
            f"thread's {r['writer_cpu_s']} s included); {r['file_mb']} MB for {r['image_areas']} "
            f"image areas = {r['mb_per_image_area']} MB per image area ({r['frames']} frames, "
            f"{r['messages']} messages, {r['dropped']} dropped); load {r['loadavg']}"
        )
    p = result.get("profile")
    if p is not None:
        lines.append(
            f"profile of one direct tunnel ({p['run']['simulated_s']} simulated s, "
            f"{p['run']['real_s']} real s under cProfile), top own time:"
        )
        for row in p["top_own_time"]:
            lines.append(f"  {row['own_s']:8.2f} s {row['calls']:>10} calls  {row['where']}")
    return "\n".join(lines)
