"""Camera-to-arm extrinsic calibration from marker pairs.

Each pair is one marker point seen by the camera (``cx,cy,cz``: camera frame, mm, OpenCV axes)
and the same point touched by the gripper (``ax,ay,az``: arm frame, mm). The rigid transform
``arm_from_camera`` minimising the squared distances is found in closed form (Kabsch/Umeyama
without scale: SVD of the cross-covariance, with the reflection fixed). Fewer than three pairs or
points that are (nearly) collinear in either frame leave the rotation undetermined and are refused.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calibration.csvtable import read_numeric_csv
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.geometry import RigidTransform, rpy_from_rotation

HEADER = ("cx", "cy", "cz", "ax", "ay", "az")
MIN_PAIRS = 3
#: Points whose second principal spread is below this (mm RMS) are collinear for our purpose.
MIN_SPREAD_MM = 1.0
SAMPLE_FILE = Path(__file__).resolve().parent / "data" / "extrinsic_pairs.csv"
DEFAULT_OUTPUT = Path(__file__).resolve().parent / "data" / "extrinsics.toml"

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class ExtrinsicFit:
    """The fitted ``arm_from_camera`` and how well it explains each pair."""

    arm_from_camera: RigidTransform
    residuals_mm: FloatArray
    rms_mm: float
    max_mm: float

    @property
    def rpy_deg(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw in degrees (config convention R = Rz Ry Rx)."""
        r, p, y = rpy_from_rotation(self.arm_from_camera.rotation)
        return math.degrees(r), math.degrees(p), math.degrees(y)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready figures."""
        return {
            "translation_mm": [round(float(v), 3) for v in self.arm_from_camera.translation],
            "rpy_deg": [round(v, 4) for v in self.rpy_deg],
            "residuals_mm": [round(float(v), 3) for v in self.residuals_mm],
            "rms_mm": round(self.rms_mm, 3),
            "max_mm": round(self.max_mm, 3),
            "pairs": len(self.residuals_mm),
        }

    def table_lines(self) -> list[str]:
        """The ``[camera.extrinsic]`` keys."""
        t = ", ".join(f"{float(v):.3f}" for v in self.arm_from_camera.translation)
        r = ", ".join(f"{v:.4f}" for v in self.rpy_deg)
        return [
            f"# Fitted by harvestbot calibrate extrinsics from {len(self.residuals_mm)} pairs "
            f"(RMS {self.rms_mm:.2f} mm).",
            f"translation_mm = [{t}]",
            f"rpy_deg = [{r}]",
        ]


def read_pairs(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read ``cx,cy,cz,ax,ay,az`` rows into (camera points, arm points), each (N, 3)."""
    source = str(path)
    data = [values for _row, values in read_numeric_csv(path, HEADER)]
    if not data:
        raise ConfigurationError("no pairs in the file", source=source)
    a = np.array(data, dtype=np.float64)
    return a[:, :3], a[:, 3:]


def _spread(points: FloatArray) -> float:
    """RMS spread along the second principal direction (0 for collinear points)."""
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return float(sv[1]) / math.sqrt(len(points)) if len(sv) > 1 else 0.0


def fit_extrinsic(
    camera_mm: FloatArray, arm_mm: FloatArray, *, source: str = "pairs"
) -> ExtrinsicFit:
    """Least-squares rigid transform with ``arm ~ R camera + t``."""
    cam = np.asarray(camera_mm, dtype=np.float64).reshape(-1, 3)
    arm = np.asarray(arm_mm, dtype=np.float64).reshape(-1, 3)
    if len(cam) != len(arm):
        raise ConfigurationError("camera and arm point counts differ", source=source)
    if len(cam) < MIN_PAIRS:
        raise ConfigurationError(
            f"need at least {MIN_PAIRS} pairs to fix a rotation, got {len(cam)}", source=source
        )
    for name, pts in (("camera", cam), ("arm", arm)):
        if _spread(pts) < MIN_SPREAD_MM:
            raise ConfigurationError(
                f"the {name} points are collinear (or coincide): the rotation about their line "
                "is undetermined; touch markers that span a plane",
                source=source,
            )
    mc, ma = cam.mean(axis=0), arm.mean(axis=0)
    cov = (arm - ma).T @ (cam - mc)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag([1.0, 1.0, d]) @ vt
    trans = ma - rot @ mc
    transform = RigidTransform(rot, trans)
    residuals = np.linalg.norm(transform.apply(cam) - arm, axis=1)
    return ExtrinsicFit(
        arm_from_camera=transform,
        residuals_mm=residuals,
        rms_mm=float(np.sqrt((residuals**2).mean())),
        max_mm=float(residuals.max()),
    )


def generate_pairs(
    arm_from_camera: RigidTransform, count: int = 12, noise_mm: float = 1.0, seed: int = 7
) -> tuple[FloatArray, FloatArray]:
    """Synthetic pairs: markers over the arm workspace seen through ``arm_from_camera`` with
    measurement noise on both sides (for the sample file and tests)."""
    rng = np.random.default_rng(seed)
    arm = np.column_stack(
        [rng.uniform(50, 1150, count), rng.uniform(200, 420, count), rng.uniform(150, 480, count)]
    )
    cam = arm_from_camera.inverse().apply(arm)
    cam += rng.normal(0, noise_mm / math.sqrt(2), cam.shape)
    arm_noisy = arm + rng.normal(0, noise_mm / math.sqrt(2), arm.shape)
    return cam, arm_noisy


def write_pairs(camera_mm: FloatArray, arm_mm: FloatArray, path: str | Path) -> None:
    """Write pairs with the ``cx,cy,cz,ax,ay,az`` header."""
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for c, a in zip(camera_mm, arm_mm, strict=True):
            w.writerow([f"{v:.2f}" for v in (*c, *a)])
