"""``harvestbot bench navigation``: route, tour and tmap2-import timings against the targets.

- a route across a synthetic farm of 100 tunnels x 100 nodes: <= 50 ms;
- the harvest tour of the paper's tunnel: <= 5 ms;
- importing a 200-node, 450-edge tmap2 file (read, YAML, convert, validate): <= 1 s.
Wall-clock times on this machine (``time.perf_counter``); the first call is reported separately
from the median because it also builds the restricted graph for the robot type.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import random
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from harvestbot.cli.map_cmd import ROOT
from harvestbot.config import RobotConfig
from harvestbot.control.navigator import Navigator
from harvestbot.core.clock import VirtualClock
from harvestbot.navigation import (
    TopoMap,
    Tour,
    harvest_tour,
    load_map,
    reachability_warnings,
    route,
    synthetic_farm,
    validate_map,
)
from harvestbot.navigation.tmap2 import load_tmap2, synthesize_tmap2
from harvestbot.sim.base import SimBase

HELP = "route, tour and tmap2 import timings (targets 50 ms, 5 ms, 1 s)"
TARGET_ROUTE_MS = 50.0
TARGET_TOUR_MS = 5.0
TARGET_IMPORT_S = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this benchmark."""
    parser.add_argument("--repeat", type=int, default=20, help="timed runs per figure")
    parser.add_argument("--robot-type", default="robot_short")
    parser.add_argument("--seed", type=int, default=1)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure and return the figures."""
    repeat = max(1, int(args.repeat))
    robot = args.robot_type
    rng = random.Random(args.seed)

    farm = synthetic_farm(100, 100)
    far = [n.name for n in farm.nodes() if n.name.startswith("t99_r2_ia")]
    t0, c0 = time.perf_counter(), time.process_time()
    first = route(farm, "station", far[len(far) // 2], robot)
    route_first_ms = _ms(t0)
    route_first_cpu_ms = (time.process_time() - c0) * 1000.0
    far_ms = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        route(farm, far[len(far) // 2], "station", robot)
        far_ms.append(_ms(t0))
    names = [n.name for n in farm.nodes() if n.restriction.allows(robot)]
    route_ms: list[float] = []
    lengths: list[float] = []
    for _ in range(repeat):
        a, b = "station", rng.choice(names)
        if rng.random() < 0.5:
            a, b = b, a
        t0 = time.perf_counter()
        r = route(farm, a, b, robot)
        route_ms.append(_ms(t0))
        lengths.append(r.length_m)

    paper = load_map(ROOT / "fixtures" / "maps" / "paper_tunnel.yaml")
    t0 = time.perf_counter()
    tour = harvest_tour(paper, robot)
    tour_first_ms = _ms(t0)
    tour_ms = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        harvest_tour(paper, robot)
        tour_ms.append(_ms(t0))

    data = synthesize_tmap2(10, 19, tall_rows=(3,))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tmap2"
        path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        import_s: list[float] = []
        import_cpu_s: list[float] = []
        for _ in range(max(3, repeat // 5)):
            t0, c0 = time.perf_counter(), time.process_time()
            report = load_tmap2(path, spacing_m=1.2)
            validate_map(report.tmap)
            reachability_warnings(report.tmap, robot)
            import_s.append(time.perf_counter() - t0)
            import_cpu_s.append(time.process_time() - c0)
        size = path.stat().st_size
    nodes_in = len(data["nodes"])
    edges_in = sum(len(n["node"]["edges"]) for n in data["nodes"])
    route_med = statistics.median(route_ms)
    tour_med = statistics.median(tour_ms)
    import_med = statistics.median(import_s)
    drive = asyncio.run(_drive_tour(paper, tour))
    return {
        "conditions": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load_avg_1min": os.getloadavg()[0],
            "repeat": repeat,
            "robot_type": robot,
        },
        "route": {
            "farm_nodes": len(farm),
            "farm_edges": farm.graph.number_of_edges(),
            "first_ms": route_first_ms,
            "first_nodes": len(first.nodes),
            "first_cpu_ms": route_first_cpu_ms,
            "far_back_median_ms": statistics.median(far_ms),
            "median_ms": route_med,
            "max_ms": max(route_ms),
            "mean_length_m": statistics.fmean(lengths),
            "target_ms": TARGET_ROUTE_MS,
            "ok": max(route_first_ms, route_med, max(far_ms)) <= TARGET_ROUTE_MS,
        },
        "tour": {
            "image_areas": len(tour.stops),
            "legs": len(tour.legs),
            "first_ms": tour_first_ms,
            "median_ms": tour_med,
            "target_ms": TARGET_TOUR_MS,
            "ok": max(tour_first_ms, tour_med) <= TARGET_TOUR_MS,
        },
        "import": {
            "tmap2_nodes": nodes_in,
            "tmap2_edges": edges_in,
            "file_bytes": size,
            "median_s": import_med,
            "max_s": max(import_s),
            "median_cpu_s": statistics.median(import_cpu_s),
            "target_s": TARGET_IMPORT_S,
            "ok": max(import_s) <= TARGET_IMPORT_S,
        },
        "drive": drive,
    }


async def _drive_tour(tmap: TopoMap, tour: Tour) -> dict[str, Any]:
    """The tour driven by the navigator on the simulated base (VirtualClock): simulated time."""
    config = RobotConfig()
    clock = VirtualClock()
    base = SimBase(config.platform, clock, tmap.station.pose)
    nav = Navigator(base, tmap, clock, config)
    t0 = time.perf_counter()
    task = asyncio.create_task(nav.follow(tour.legs))
    while not task.done():
        await clock.advance(1.0)
    await task
    return {
        "sim_s": clock.now(),
        "real_s": time.perf_counter() - t0,
        "odometer_m": base.odometer_m,
        "tour_m": tour.length_m,
    }


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    c, r, t, i = result["conditions"], result["route"], result["tour"], result["import"]
    d = result["drive"]

    def ok(flag: bool) -> str:
        return "ok" if flag else "MISSED"

    return "\n".join(
        [
            f"python {c['python']}, {c['cpus']} cpus, load {c['load_avg_1min']:.2f}, "
            f"{c['repeat']} runs, robot {c['robot_type']}",
            f"route  farm {r['farm_nodes']} nodes/{r['farm_edges']} edges: first "
            f"{r['first_ms']:.1f} ms (cpu {r['first_cpu_ms']:.1f} ms; station to tunnel 99, "
            f"{r['first_nodes']} nodes, incl. the restricted graph), back "
            f"{r['far_back_median_ms']:.2f} ms, random pairs median "
            f"{r['median_ms']:.2f} ms, max {r['max_ms']:.2f} ms (target {r['target_ms']:.0f} ms) "
            f"{ok(r['ok'])}",
            f"tour   paper tunnel {t['image_areas']} image areas, {t['legs']} legs: first "
            f"{t['first_ms']:.2f} ms, median {t['median_ms']:.2f} ms (target "
            f"{t['target_ms']:.0f} ms) {ok(t['ok'])}",
            f"import tmap2 {i['tmap2_nodes']} nodes/{i['tmap2_edges']} edges "
            f"({i['file_bytes'] / 1e3:.0f} kB): median {i['median_s'] * 1000:.0f} ms (cpu "
            f"{i['median_cpu_s'] * 1000:.0f} ms), max "
            f"{i['max_s'] * 1000:.0f} ms (target {i['target_s']:.0f} s) {ok(i['ok'])}",
            f"drive  paper tour on the simulated base: {d['sim_s']:.0f} s simulated in "
            f"{d['real_s']:.2f} s real, odometer {d['odometer_m']:.1f} m of {d['tour_m']:.1f} m",
        ]
    )
