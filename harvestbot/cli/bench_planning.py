"""``harvestbot bench planning``: makespan of one arm, two arms ``paper`` and two arms ``optimal``
over seeded image areas, the speedups over one arm, and the planning time per area.

Areas: 1200 mm of table (one image area spanning the rail), 2-12 ripe berries with x uniform over
[60, 1140] mm, hanging heights, diameters and depth jitter from the scene generator's "Lusa"
parameters, and each of the twelve blocks occupied with probability 0.25. The one-arm baseline
is arm 1 alone on the whole rail (the second arm dismounted, x limits 0..rail length), so it can
reach every berry the two arms can. An area is *balanced* when the berries left and right of the
rail's middle differ by at most one (the paper's section split).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

from harvestbot.cli._common import add_config_option, config_from_args
from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, BlockName, Target
from harvestbot.planning.order import plan_order
from harvestbot.planning.separation import blocks_from_names
from harvestbot.sim.scene import TableSpec
from harvestbot.sim.scenegen import BERRY_PLANE_Y_MM, hanging_height, ripe_diameter

HELP = "harvest-order makespans (1 arm, 2 arms paper/optimal), speedups, planning time"
BLOCK_PROBABILITY = 0.25


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of this benchmark."""
    parser.add_argument("--areas", type=int, default=200, help="image areas (default 200)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--timing-areas",
        type=int,
        default=200,
        help="extra 12-berry areas timed for the planning-time percentiles (default 200)",
    )
    parser.add_argument(
        "--safety-areas",
        type=int,
        default=0,
        help="also check this many random areas (0-12 berries anywhere on the rail, random "
        "blocks and starts) for safety violations with both orders (default 0)",
    )
    add_config_option(parser)


def safety_area(
    rng: np.random.Generator, config: RobotConfig
) -> tuple[list[Target], dict[ArmId, Vec3]]:
    """A stress area: 0-12 berries anywhere on the rail (some out of reach), random blocks, and
    random start positions at least the safety distance apart."""
    n = int(rng.integers(0, 13))
    out: list[Target] = []
    for i in range(n):
        p = Vec3(
            float(rng.uniform(0, config.rail.length_mm)),
            float(rng.uniform(240, 360)),
            float(rng.uniform(200, 440)),
        )
        bottom = {b for b in BlockName if rng.random() < 0.5}
        top = {b for b in BlockName if rng.random() < 0.5}
        out.append(Target(f"s{i}", p, float(rng.uniform(15, 55)), blocks_from_names(bottom, top)))
    x1 = float(rng.uniform(0, 600))
    x2 = float(rng.uniform(max(600.0, x1 + config.rail.safety_distance_mm), 1200))
    return out, {ArmId.ARM1: Vec3(x1, 0, 0), ArmId.ARM2: Vec3(x2, 0, 0)}


def random_area(rng: np.random.Generator, n: int, tag: str = "") -> list[Target]:
    """``n`` ripe berries over one image area (no two overlapping)."""
    table = TableSpec()
    out: list[Target] = []
    while len(out) < n:
        d = ripe_diameter(rng)
        p = Vec3(
            float(rng.uniform(60.0, 1140.0)),
            BERRY_PLANE_Y_MM + float(rng.normal(0, 12)),
            hanging_height(rng, table),
        )
        if any(p.distance_to(t.position) < 0.9 * (d + t.diameter_mm) / 2 for t in out):
            continue
        bottom = {b for b in BlockName if rng.random() < BLOCK_PROBABILITY}
        top = {b for b in BlockName if rng.random() < BLOCK_PROBABILITY}
        out.append(Target(f"{tag}b{len(out) + 1}", p, d, blocks_from_names(bottom, top)))
    return out


def one_arm_config(config: RobotConfig) -> RobotConfig:
    """Arm 1 alone with the whole rail (the second arm dismounted)."""
    arm1 = config.arm(ArmId.ARM1)
    wide = arm1.model_copy(
        update={"x": arm1.x.model_copy(update={"max_mm": config.rail.length_mm})}
    )
    return config.model_copy(update={"arms": (wide,)})


def subsection_counts(targets: list[Target], rail_length_mm: float) -> tuple[int, int, int, int]:
    """Berries in the paper's subsections (Q_a1L, Q_a1R, Q_a2L, Q_a2R): quarters of the rail."""
    q = [0, 0, 0, 0]
    for t in targets:
        q[min(3, max(0, int(4 * t.position.x // rail_length_mm)))] += 1
    return (q[0], q[1], q[2], q[3])


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Measure and return the figures."""
    if not 1 <= args.areas <= 100_000:
        raise ConfigurationError("must be 1-100000", key="--areas")
    if not 0 <= args.timing_areas <= 100_000:
        raise ConfigurationError("must be 0-100000", key="--timing-areas")
    config = config_from_args(args)
    single = one_arm_config(config)
    rng = np.random.default_rng(args.seed)
    rows: list[dict[str, Any]] = []
    plan_ms: dict[str, list[float]] = {"paper": [], "optimal": []}
    violations = {"paper": 0, "optimal": 0}
    for i in range(args.areas):
        n = int(rng.integers(2, 13))
        targets = random_area(rng, n, f"a{i}-")
        one = plan_order(targets, 1, single, "one_arm")
        row: dict[str, Any] = {"n": n, "one_arm_s": one.makespan_s}
        q = subsection_counts(targets, config.rail.length_mm)
        q1 = q[0] + q[1]
        row["imbalance"] = abs(2 * q1 - n) / n
        row["balanced"] = 2 * q1 == n and abs(q[0] - q[1]) <= 1 and abs(q[2] - q[3]) <= 1
        row["equal_sections"] = 2 * q1 == n
        picked = {"one_arm": sum(len(a.targets) for a in one.arms)}
        for method in ("paper", "optimal"):
            t0 = time.perf_counter()
            plan = plan_order(targets, 2, config, method)  # type: ignore[arg-type]
            plan_ms[method].append((time.perf_counter() - t0) * 1000)
            violations[method] += len(plan.violations())
            row[f"{method}_s"] = plan.makespan_s
            picked[method] = sum(len(a.targets) for a in plan.arms)
        if len(set(picked.values())) != 1:
            row["unequal_picks"] = picked
        rows.append(row)
    # Wall time suffers from whatever else runs on the machine; the thread's CPU time is what the
    # planner itself costs. Both are reported, with the load average while measuring.
    timing_ms: dict[str, list[float]] = {"paper": [], "optimal": []}
    cpu_ms: dict[str, list[float]] = {"paper": [], "optimal": []}
    load_before = os.getloadavg()[0]
    for j in range(args.timing_areas):
        targets = random_area(rng, 12, f"t{j}-")
        for method in ("paper", "optimal"):
            t0, c0 = time.perf_counter(), time.thread_time()
            plan_order(targets, 2, config, method)  # type: ignore[arg-type]
            cpu_ms[method].append((time.thread_time() - c0) * 1000)
            timing_ms[method].append((time.perf_counter() - t0) * 1000)
    load_after = os.getloadavg()[0]
    if not 0 <= args.safety_areas <= 1_000_000:
        raise ConfigurationError("must be 0-1000000", key="--safety-areas")
    stress = {"areas": args.safety_areas, "plans": 0, "violations": 0, "picks": 0}
    for _ in range(args.safety_areas):
        targets, starts = safety_area(rng, config)
        for method in ("paper", "optimal"):
            plan = plan_order(targets, 2, config, method, starts)  # type: ignore[arg-type]
            stress["plans"] += 1
            stress["violations"] += len(plan.violations())
            stress["picks"] += sum(len(a.targets) for a in plan.arms)

    def speedups(sel: list[dict[str, Any]]) -> dict[str, Any]:
        if not sel:
            return {"areas": 0}
        one = sum(r["one_arm_s"] for r in sel)
        out: dict[str, Any] = {"areas": len(sel), "one_arm_total_s": round(one, 2)}
        for m in ("paper", "optimal"):
            two = sum(r[f"{m}_s"] for r in sel)
            out[f"{m}_total_s"] = round(two, 2)
            out[f"{m}_speedup"] = round(one / two, 3)
            out[f"{m}_speedup_median"] = round(
                statistics.median(r["one_arm_s"] / r[f"{m}_s"] for r in sel), 3
            )
        out["mean_imbalance"] = round(statistics.mean(r["imbalance"] for r in sel), 3)
        return out

    balanced = [r for r in rows if r["balanced"]]
    return {
        "areas": len(rows),
        "seed": args.seed,
        "berries_per_area": "2-12",
        "balanced_rule": (
            "uniformly distributed: Q_a1 = Q_a2 and, in each section, the left and right "
            "subsections differ by at most one berry"
        ),
        "balanced": speedups(balanced),
        "equal_sections": speedups([r for r in rows if r["equal_sections"]]),
        "all": speedups(rows),
        "by_size": {
            label: speedups([r for r in rows if lo <= r["n"] <= hi])
            for label, (lo, hi) in {"2-4": (2, 4), "5-8": (5, 8), "9-12": (9, 12)}.items()
        },
        "paper_reported_speedup": round(6.1 / 4.6, 3),
        "safety_violations": violations,
        "unequal_picks": sum(1 for r in rows if "unequal_picks" in r),
        "planning_ms_all_areas": {
            m: {"p50": round(_pct(v, 50), 3), "p99": round(_pct(v, 99), 3)}
            for m, v in plan_ms.items()
        },
        "planning_ms_12_berries": {
            m: {
                "areas": len(v),
                "p50": round(_pct(v, 50), 3),
                "p99": round(_pct(v, 99), 3),
                "max": round(max(v), 3) if v else None,
                "cpu_p50": round(_pct(cpu_ms[m], 50), 3),
                "cpu_p99": round(_pct(cpu_ms[m], 99), 3),
                "cpu_max": round(max(cpu_ms[m]), 3) if v else None,
            }
            for m, v in timing_ms.items()
        },
        "load_average_1min": [round(load_before, 2), round(load_after, 2)],
        "safety_check": stress,
        "cpus": os.cpu_count(),
    }


def report(result: dict[str, Any]) -> str:
    """The figures as text."""
    lines = [
        f"harvest order over {result['areas']} areas (2-12 ripe berries, seed {result['seed']})"
    ]
    for key in ("balanced", "equal_sections", "all"):
        s = result[key]
        if not s.get("areas"):
            lines.append(f"  {key}: no areas")
            continue
        lines.append(
            f"  {key} ({s['areas']} areas, mean imbalance {s['mean_imbalance']}): one arm "
            f"{s['one_arm_total_s']} s; paper {s['paper_total_s']} s = x{s['paper_speedup']} "
            f"(median x{s['paper_speedup_median']}); optimal {s['optimal_total_s']} s = "
            f"x{s['optimal_speedup']} (median x{s['optimal_speedup_median']})"
        )
    for label, s in result["by_size"].items():
        if s.get("areas"):
            lines.append(
                f"  {label} berries ({s['areas']} areas): paper x{s['paper_speedup']}, "
                f"optimal x{s['optimal_speedup']}"
            )
    lines.append(
        f"  paper's field measurement: x{result['paper_reported_speedup']} (6.1 s / 4.6 s)"
    )
    lines.append(f"  safety-distance violations: {result['safety_violations']}")
    for m, t in result["planning_ms_12_berries"].items():
        lines.append(
            f"  planning time, 12 berries, both arms, {m}: wall p50 {t['p50']} / p99 {t['p99']} / "
            f"max {t['max']} ms; CPU p50 {t['cpu_p50']} / p99 {t['cpu_p99']} / max "
            f"{t['cpu_max']} ms ({t['areas']} areas)"
        )
    st = result["safety_check"]
    if st["areas"]:
        lines.append(
            f"  safety check: {st['areas']} random areas, {st['plans']} plans, {st['picks']} "
            f"picks: {st['violations']} violations"
        )
    la = result["load_average_1min"]
    lines.append(f"  load average while timing: {la[0]} -> {la[1]} on {result['cpus']} CPUs")
    return "\n".join(lines)
