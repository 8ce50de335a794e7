"""What a trial's result depends on besides its spec: the code and the configuration.

- ``code_version()``: harvestbot's version and a hash of the installed package's own source files
  (every ``*.py`` and data file under ``harvestbot/``), so an uncommitted edit changes it too
  (``git describe`` would not see one, and a worker has no git checkout);
- ``config_hash(robot, config)``: a hash of the robot configuration (every key, defaults included)
  and of the evaluation configuration (controller settings, vision variants);
- ``environment(robot, config)``: what a worker must share with the client for its results to be
  the client's: the two above plus the versions of the libraries the simulation computes with.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
from importlib import metadata
from pathlib import Path

import harvestbot
from harvestbot import __version__
from harvestbot.config.models import RobotConfig
from harvestbot.eval.configs import EvalConfig

#: Files of the package that make up its behaviour (sources and the data files it loads).
SOURCE_SUFFIXES = (".py", ".toml", ".yaml", ".json", ".csv")
#: Libraries whose numbers the simulation uses: a different version may change a result.
NUMERIC_LIBRARIES = ("numpy", "scipy", "opencv-python-headless", "pymunk", "networkx", "pydantic")


@functools.cache
def source_hash() -> str:
    """SHA-256 (hex) of the package's source files, by path and content, in path order."""
    root = Path(harvestbot.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in SOURCE_SUFFIXES):
        if "__pycache__" in path.parts:
            continue
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def code_version() -> str:
    """``<harvestbot version>+<first 16 hex digits of source_hash()>``, e.g. ``0.1.0+3f2a...``."""
    return f"{__version__}+{source_hash()[:16]}"


def config_hash(robot: RobotConfig, config: EvalConfig) -> str:
    """SHA-256 (hex, 16 digits) of the robot configuration and the evaluation configuration."""
    text = json.dumps(
        {"robot": robot.model_dump(mode="json"), "eval": config.as_dict()},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def library_versions() -> dict[str, str]:
    """Python's and the numeric libraries' versions (``missing`` for one not installed)."""
    out = {"python": platform.python_version()}
    for name in NUMERIC_LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def environment(robot: RobotConfig, config: EvalConfig) -> dict[str, str]:
    """Everything a worker must share with the client (see the module docstring)."""
    return {
        "harvestbot": __version__,
        "code_version": code_version(),
        "config_hash": config_hash(robot, config),
        **library_versions(),
    }


def differences(mine: dict[str, str], theirs: dict[str, str]) -> list[str]:
    """``key: mine != theirs`` for every key where the two environments differ."""
    keys = sorted(mine.keys() | theirs.keys())
    return [
        f"{k}: {mine.get(k, 'absent')} here, {theirs.get(k, 'absent')} there"
        for k in keys
        if mine.get(k) != theirs.get(k)
    ]
