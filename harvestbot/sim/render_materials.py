"""Colours of what the simulated camera sees, as OpenCV HSV (H 0-179, S and V 0-255).

The sunlight model is the inverse of the paper's equations (1)-(2): a ripe berry's mean
saturation and value at sunlight x are ``s(x)`` and ``v(x)`` plus a per-berry residual whose
spread gives R^2 of about 0.86 (config ``vision.light.*_residual_sd``). The same camera response
(auto exposure and white balance flattening colour in bright light) acts on every other material:
its reference saturation and value, stated for dim light (x = 0), are scaled by ``s(x)/s(0)`` and
``v(x)/v(0)``. Everything else (hue, per-object spread) is drawn per object from a seeded
generator so that no two berries, leaves or props share an exact colour.
"""

from __future__ import annotations

import math
import random
import zlib
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from harvestbot.config.models import LightModelConfig
from harvestbot.vision.light import expected_sv

#: Turning berries turn red from the tip upwards; the red part's extent along the fruit is
#: ``clip((ripeness - RED_FROM) / RED_SPAN, 0, 1) ** 2`` (the red creeps up slowly at first, then
#: covers the shoulders), so every berry at or above 0.8 is all red and one at 0.75 is red over
#: about the lower two thirds.
RED_FROM = 0.5
RED_SPAN = 0.3


@dataclass(frozen=True, slots=True)
class Hsv:
    """A mean colour (floats: H 0-180 circular, S and V 0-255)."""

    h: float
    s: float
    v: float


class Rand(Protocol):
    """What the colour draws need: ``random.Random`` and ``numpy.random.Generator`` both fit."""

    def random(self) -> float:
        """Uniform in [0, 1)."""
        ...

    def uniform(self, low: float, high: float) -> float:
        """Uniform in [low, high)."""
        ...


def gauss(rng: Rand, mean: float, sd: float) -> float:
    """A normal draw from two uniforms (Box-Muller), for either kind of generator."""
    u1 = max(float(rng.random()), 1e-12)
    return mean + sd * math.sqrt(-2.0 * math.log(u1)) * math.cos(
        2.0 * math.pi * float(rng.random())
    )


def object_rng(scene_key: int, object_id: str, salt: int = 0) -> random.Random:
    """A generator that depends only on the scene and the object (stable across frames).

    ``random.Random`` because it is created in microseconds; array noise comes from the
    renderer's noise tile instead.
    """
    return random.Random((scene_key << 40) ^ (zlib.crc32(object_id.encode()) << 8) ^ salt)


class Illumination:
    """The camera response at one sunlight level (see the module docstring)."""

    def __init__(self, light: LightModelConfig, sunlight: float) -> None:
        self.light = light
        self.sunlight = float(sunlight)
        self.s_ripe, self.v_ripe = expected_sv(light, sunlight)
        s0, v0 = expected_sv(light, 0.0)
        self.s_factor = self.s_ripe / s0
        self.v_factor = self.v_ripe / v0
        #: 0 in dim light, 1 in full sun: shading contrast and highlight strength grow with it.
        self.sun = float(np.clip(sunlight / max(light.sunlight_max, 1.0), 0.0, 1.0))

    def material(self, h: float, s_ref: float, v_ref: float) -> Hsv:
        """A material's colour at this light from its dim-light reference S and V."""
        return Hsv(h % 180.0, min(255.0, s_ref * self.s_factor), min(255.0, v_ref * self.v_factor))

    def ripe_berry(self, rng: Rand) -> Hsv:
        """Mean colour of one ripe berry: equations (1)-(2) plus the fit residual."""
        hue = gauss(rng, 1.0, 2.2) % 180.0
        s = self.s_ripe + gauss(rng, 0.0, self.light.s_residual_sd)
        v = self.v_ripe + gauss(rng, 0.0, self.light.v_residual_sd)
        return Hsv(hue, float(np.clip(s, 0, 255)), float(np.clip(v, 0, 255)))

    def unripe_part(self, ripeness: float, rng: Rand) -> Hsv:
        """The not-yet-red colour of a berry: green, whitish, or the pink-white shoulders."""
        if ripeness < 0.3:  # green
            return self.material(rng.uniform(34, 46), rng.uniform(120, 190), rng.uniform(120, 160))
        if ripeness < 0.5:  # white, with a green cast
            return self.material(rng.uniform(26, 38), rng.uniform(45, 95), rng.uniform(170, 210))
        # Shoulders of a turning berry: white to pale pink-orange.
        return self.material(rng.uniform(10, 28), rng.uniform(40, 110), rng.uniform(165, 205))

    def turning_red(self, rng: Rand) -> Hsv:
        """The red of a turning berry's tip: lighter and more orange than a ripe berry."""
        base = self.ripe_berry(rng)
        return Hsv(
            (base.h + rng.uniform(2, 5)) % 180, base.s * rng.uniform(0.72, 0.9), base.v * 1.08
        )

    def calyx(self, rng: Rand) -> Hsv:
        """The green sepals on top of a berry."""
        return self.material(rng.uniform(36, 55), rng.uniform(130, 200), rng.uniform(80, 120))

    def leaf(self, rng: Rand) -> Hsv:
        """A leaf: mostly green; now and then an old yellow-brown one."""
        if rng.random() < 0.1:
            return self.material(rng.uniform(16, 28), rng.uniform(110, 180), rng.uniform(80, 130))
        return self.material(rng.uniform(36, 58), rng.uniform(110, 210), rng.uniform(60, 140))

    def stem(self, rng: Rand) -> Hsv:
        """A peduncle or petiole: green, some red-tinged where the sun reaches them."""
        if rng.random() < 0.12:
            return self.material(rng.uniform(2, 12), rng.uniform(110, 170), rng.uniform(80, 120))
        return self.material(rng.uniform(30, 45), rng.uniform(90, 150), rng.uniform(70, 120))

    def red_prop(self, rng: Rand) -> Hsv:
        """A red non-berry object (plant label, sign, crate, tape): as red as a berry or redder."""
        hue = (rng.uniform(172, 180) if rng.random() < 0.5 else rng.uniform(0, 6)) % 180
        return self.material(hue, rng.uniform(150, 240), rng.uniform(110, 200))


#: Greys of the table-top gutter and the arms (H, S, V reference).
GUTTER_COLOURS: tuple[tuple[float, float, float], ...] = (
    (100.0, 12.0, 38.0),  # black plastic
    (20.0, 10.0, 185.0),  # white polythene
    (105.0, 18.0, 120.0),  # galvanised steel
)
BOX_MATERIALS: dict[str, tuple[float, float, float]] = {
    "aluminium": (105.0, 14.0, 165.0),
    "black": (110.0, 20.0, 35.0),
    "white": (25.0, 12.0, 215.0),
}
