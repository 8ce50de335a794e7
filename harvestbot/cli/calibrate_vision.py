"""``harvestbot calibrate light SAMPLES.csv`` and ``harvestbot calibrate extrinsics PAIRS.csv``.

Both print the fit (``--json`` for machine-readable output), write a TOML fragment with the new
config table (``--out``, default in ``calibration/data/``) and, with ``--update-config FILE``,
rewrite that table in a robot config in place (after checking the result still validates).
"""

from __future__ import annotations

import argparse
from typing import Any

from calibration import extrinsics, light
from harvestbot.cli._common import add_json_option, output_path, print_json


def register(group: Any) -> None:
    """Add ``light`` and ``extrinsics`` to the ``calibrate`` group."""
    lp = group.add_parser("light", help="fit equations (1)-(2) from ir,h,s,v samples")
    lp.add_argument("samples", metavar="SAMPLES.csv", help="CSV with header ir,h,s,v")
    _outputs(lp, light.DEFAULT_OUTPUT, "[vision.light]")
    add_json_option(lp)
    lp.set_defaults(handler=_light)

    ep = group.add_parser("extrinsics", help="fit the camera-to-arm transform from marker pairs")
    ep.add_argument("pairs", metavar="PAIRS.csv", help="CSV with header cx,cy,cz,ax,ay,az (mm)")
    _outputs(ep, extrinsics.DEFAULT_OUTPUT, "[camera.extrinsic]")
    add_json_option(ep)
    ep.set_defaults(handler=_extrinsics)


def _outputs(p: argparse.ArgumentParser, default: Any, table: str) -> None:
    p.add_argument(
        "--out", metavar="FILE", default=str(default), help=f"TOML fragment with {table}"
    )
    p.add_argument(
        "--update-config", metavar="FILE", default=None, help=f"rewrite {table} in this config"
    )


def _light(args: argparse.Namespace) -> None:
    fit = light.fit_light_model(*light.read_samples(args.samples), source=args.samples)
    lines = light.light_table_lines(fit)
    light.write_fragment(output_path(args.out, "light model"), "vision.light", lines)
    if args.update_config:
        light.update_config_file(args.update_config, "vision.light", lines)
    if args.json:
        print_json({**fit.as_dict(), "written": args.out, "config": args.update_config})
        return
    print(f"light model from {fit.samples} samples ({args.samples}):")
    print(f"  s(x) = {fit.s2:.6g} x^2 + {fit.s1:.6g} x + {fit.s0:.6g}   R^2 = {fit.r2_s:.3f}")
    print(f"  v(x) = {fit.v1:.6g} x + {fit.v0:.6g}   R^2 = {fit.r2_v:.3f}")
    print(f"  residual SD: s {fit.s_residual_sd:.2f}, v {fit.v_residual_sd:.2f}")
    print(f"  hue: circular mean {fit.hue_mean:.1f}, SD {fit.hue_sd:.1f} (no light dependence)")
    print(f"wrote [vision.light] to {args.out}")
    if args.update_config:
        print(f"updated [vision.light] in {args.update_config}")


def _extrinsics(args: argparse.Namespace) -> None:
    cam, arm = extrinsics.read_pairs(args.pairs)
    fit = extrinsics.fit_extrinsic(cam, arm, source=args.pairs)
    lines = fit.table_lines()
    light.write_fragment(output_path(args.out, "extrinsic"), "camera.extrinsic", lines)
    if args.update_config:
        light.update_config_file(
            args.update_config, "camera.extrinsic", lines, drop_inline=("camera", "extrinsic")
        )
    if args.json:
        print_json({**fit.as_dict(), "written": args.out, "config": args.update_config})
        return
    t = ", ".join(f"{float(v):.2f}" for v in fit.arm_from_camera.translation)
    r = ", ".join(f"{v:.3f}" for v in fit.rpy_deg)
    print(f"arm_from_camera from {len(cam)} pairs ({args.pairs}):")
    print(f"  translation_mm = [{t}]")
    print(f"  rpy_deg = [{r}]")
    for i, res in enumerate(fit.residuals_mm, start=1):
        print(f"  pair {i:>3}: residual {res:.2f} mm")
    print(f"  overall: RMS {fit.rms_mm:.2f} mm, max {fit.max_mm:.2f} mm")
    print(f"wrote [camera.extrinsic] to {args.out}")
    if args.update_config:
        print(f"updated [camera.extrinsic] in {args.update_config}")
