"""Fit of the light model, paper equations (1) and (2), from recorded samples.

A sample is one ripe berry seen at one sunlight level: the gripper's IR reading with the emitters
off (``ir``) and the berry region's mean hue, saturation and value in OpenCV units (``h,s,v``).
Saturation is fitted with a quadratic in the reading, value with a straight line (least squares);
hue is summarised by its circular mean and spread (the paper found no dependence). The result goes
to ``[vision.light]`` of the robot config: a TOML fragment, and optionally in place in a config.

``generate_samples`` makes a synthetic 243-row data set like the paper's (which is not published):
readings over a day's sunlight curve, colours from the equations plus residual noise chosen so the
fits give R^2 of about 0.86.
"""

from __future__ import annotations

import csv
import math
import re
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.csvtable import read_numeric_csv
from harvestbot.config.loader import validate_mapping
from harvestbot.config.models import LightModelConfig, RobotConfig
from harvestbot.core.errors import ConfigurationError

HEADER = ("ir", "h", "s", "v")
#: Fewer samples than this cannot fit a quadratic with a meaningful R^2.
MIN_SAMPLES = 6
#: The paper's goodness of fit for both equations.
TARGET_R2 = 0.86
#: The sample file shipped with the repository.
SAMPLE_FILE = Path(__file__).resolve().parent / "data" / "light_samples.csv"
#: Where ``calibrate light`` writes the fitted coefficients by default.
DEFAULT_OUTPUT = Path(__file__).resolve().parent / "data" / "light_model.toml"

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LightFit:
    """Fitted coefficients, goodness of fit and residual spreads."""

    s2: float
    s1: float
    s0: float
    v1: float
    v0: float
    r2_s: float
    r2_v: float
    s_residual_sd: float
    v_residual_sd: float
    hue_mean: float
    hue_sd: float
    samples: int
    sunlight_max: float

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready figures."""
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    def config(self) -> LightModelConfig:
        """The config section these coefficients make."""
        return LightModelConfig(
            s2=self.s2,
            s1=self.s1,
            s0=self.s0,
            v1=self.v1,
            v0=self.v0,
            s_residual_sd=min(100.0, self.s_residual_sd),
            v_residual_sd=min(100.0, self.v_residual_sd),
            sunlight_max=self.sunlight_max,
        )


def read_samples(path: str | Path) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Read ``ir,h,s,v`` rows; ConfigurationError naming the file and row on bad input."""
    source = str(path)
    data: list[list[float]] = []
    for i, values in read_numeric_csv(path, HEADER):
        ir, h, s, v = values
        if ir < 0 or not 0 <= h < 180 or not 0 <= s <= 255 or not 0 <= v <= 255:
            raise ConfigurationError(
                "expected ir >= 0, 0 <= h < 180, 0 <= s, v <= 255",
                source=source,
                key=f"row {i}",
            )
        data.append(values)
    if len(data) < MIN_SAMPLES:
        raise ConfigurationError(
            f"need at least {MIN_SAMPLES} samples, got {len(data)}", source=source
        )
    a = np.array(data, dtype=np.float64)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def _r2(y: FloatArray, fitted: FloatArray) -> float:
    total = float(((y - y.mean()) ** 2).sum())
    if total <= 0:
        return 1.0
    return 1.0 - float(((y - fitted) ** 2).sum()) / total


def fit_light_model(
    ir: FloatArray, h: FloatArray, s: FloatArray, v: FloatArray, *, source: str = "samples"
) -> LightFit:
    """Least-squares fit of equations (1) (quadratic) and (2) (linear)."""
    if len(ir) < MIN_SAMPLES:
        raise ConfigurationError(f"need at least {MIN_SAMPLES} samples", source=source)
    if float(np.ptp(ir)) <= 0:
        raise ConfigurationError("all samples have the same sunlight reading", source=source)
    s_coef = np.polyfit(ir, s, 2)
    v_coef = np.polyfit(ir, v, 1)
    s_fit = np.polyval(s_coef, ir)
    v_fit = np.polyval(v_coef, ir)
    # Hue is circular (0 = 179 + 1): average on the circle.
    angle = h * (2 * math.pi / 180)
    c, si = float(np.cos(angle).mean()), float(np.sin(angle).mean())
    hue_mean = (math.atan2(si, c) * 180 / (2 * math.pi)) % 180
    resultant = min(1.0, math.hypot(c, si))
    hue_sd = math.sqrt(-2 * math.log(max(resultant, 1e-12))) * 180 / (2 * math.pi)
    dof_s, dof_v = max(1, len(ir) - 3), max(1, len(ir) - 2)
    return LightFit(
        s2=float(s_coef[0]),
        s1=float(s_coef[1]),
        s0=float(s_coef[2]),
        v1=float(v_coef[0]),
        v0=float(v_coef[1]),
        r2_s=_r2(s, s_fit),
        r2_v=_r2(v, v_fit),
        s_residual_sd=math.sqrt(float(((s - s_fit) ** 2).sum()) / dof_s),
        v_residual_sd=math.sqrt(float(((v - v_fit) ** 2).sum()) / dof_v),
        hue_mean=hue_mean,
        hue_sd=hue_sd,
        samples=len(ir),
        sunlight_max=float(max(1.0, min(5000.0, float(ir.max())))),
    )


def generate_samples(
    count: int = 243, seed: int = 2019, light: LightModelConfig | None = None
) -> list[tuple[float, float, float, float]]:
    """A synthetic data set like the paper's: ``count`` rows of (ir, h, s, v).

    Readings follow a day's sunlight: ``400 sin(pi t)`` for sample times t spread over the day,
    with cloud dips; colours come from the equations plus Gaussian residuals sized so that the
    fits have R^2 of about ``TARGET_R2`` (the paper's 0.86) over these readings.
    """
    light = light or LightModelConfig()
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.03, 0.97, count))
    clouds = np.where(rng.random(count) < 0.2, rng.uniform(0.3, 0.8, count), 1.0)
    ir = light.sunlight_max * np.sin(math.pi * t) * clouds + rng.normal(0, 8, count)
    ir = np.clip(ir, 0, None)
    s_model = light.s2 * ir**2 + light.s1 * ir + light.s0
    v_model = light.v1 * ir + light.v0
    # Residual SDs that give R^2 = target over these readings: var_res = var_model (1-R^2)/R^2.
    k = math.sqrt((1 - TARGET_R2) / TARGET_R2)
    s = s_model + rng.normal(0, float(s_model.std()) * k, count)
    v = v_model + rng.normal(0, float(v_model.std()) * k, count)
    h = np.mod(rng.normal(1.0, 2.0, count), 180.0)
    return [
        (round(float(a), 1), round(float(b), 1) % 180.0, round(float(c), 1), round(float(d), 1))
        for a, b, c, d in zip(ir, h, s, v, strict=True)
    ]


def write_samples(rows: list[tuple[float, float, float, float]], path: str | Path) -> None:
    """Write rows with the ``ir,h,s,v`` header."""
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        w.writerows(rows)


def light_table_lines(fit: LightFit) -> list[str]:
    """The ``[vision.light]`` keys for these coefficients."""
    cfg = fit.config()
    return [
        f"# Fitted by harvestbot calibrate light from {fit.samples} samples "
        f"(R^2 s {fit.r2_s:.3f}, v {fit.r2_v:.3f}).",
        f"s2 = {cfg.s2:.8g}",
        f"s1 = {cfg.s1:.8g}",
        f"s0 = {cfg.s0:.8g}",
        f"v1 = {cfg.v1:.8g}",
        f"v0 = {cfg.v0:.8g}",
        f"s_residual_sd = {cfg.s_residual_sd:.4g}",
        f"v_residual_sd = {cfg.v_residual_sd:.4g}",
        f"sunlight_max = {cfg.sunlight_max:.6g}",
    ]


_HEADER_RE = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\]?\s*(#.*)?$")


def set_toml_table(
    text: str, table: str, lines: list[str], *, drop_inline: tuple[str, str] | None = None
) -> str:
    """``text`` with the body of ``[table]`` replaced by ``lines`` (the table appended if absent).

    ``drop_inline=(parent, key)`` also removes a one-line ``key = {...}`` from ``[parent]`` (an
    inline table that the new ``[table]`` would otherwise define twice).
    """
    out: list[str] = []
    current: str | None = None
    replaced = False
    skipping = False
    for raw in text.splitlines():
        m = _HEADER_RE.match(raw)
        if m:
            current = m.group(1).replace(" ", "")
            skipping = current == table
            if skipping:
                out.append(f"[{table}]")
                out.extend(lines)
                replaced = True
                continue
        if skipping:
            continue
        if (
            drop_inline is not None
            and current == drop_inline[0]
            and re.match(rf"^\s*{re.escape(drop_inline[1])}\s*=", raw)
        ):
            continue
        out.append(raw)
    if not replaced:
        if out and out[-1].strip():
            out.append("")
        out.append(f"[{table}]")
        out.extend(lines)
    return "\n".join(out) + "\n"


def update_config_file(path: str | Path, table: str, lines: list[str], **kw: Any) -> None:
    """Rewrite one table of a robot config in place, after checking the result still loads."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("file not found", source=str(p))
    new_text = set_toml_table(p.read_text(encoding="utf-8"), table, lines, **kw)
    try:
        data = tomllib.loads(new_text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigurationError(
            f"cannot update this file safely (result is not valid TOML: {e})", source=str(p)
        ) from None
    validate_mapping(RobotConfig, data, str(p))
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(new_text, encoding="utf-8")
    tmp.replace(p)


def write_fragment(path: str | Path, table: str, lines: list[str]) -> None:
    """Write a TOML fragment holding one table (to paste into, or merge with, a config)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join([f"[{table}]", *lines]) + "\n", encoding="utf-8")
