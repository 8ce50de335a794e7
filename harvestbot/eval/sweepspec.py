"""A sweep file: a grid of ``[planning]`` / ``[vision]`` settings and a seed range, checked.

::

    [sweep]
    name = "push depth under the target"
    base = "harvestbot"      # the evaluation configuration the grid changes (or "paper")
    seeds = "1-16"           # or a list [1, 2, 5]
    targets = { E = 20 }     # targets per growth type (or scale = 0.2 of the paper's counts)
    cycle_repeats = 0        # runs of the Table 4 test list per seed (default 1)
    # cycle_tests = [[1, 2], [2, 5]]   # or these (arms, ripe berries) test areas per seed
    baseline = { planning = { under_push_mm = 5.0 } }   # default: the first value of every key

    [grid.planning]
    under_push_mm = [5.0, 15.0]

Every combination of the grid's values is one setting; a setting is named by the keys that take
more than one value (``under_push_mm=15``). Every problem is a ConfigurationError naming the
file and the key.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from harvestbot.config.loader import describe_validation_error, read_toml
from harvestbot.config.models import RobotConfig
from harvestbot.control.area import HarvestSettings
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import GrowthType
from harvestbot.eval.configs import CONFIGS, EvalConfig
from harvestbot.eval.protocol import (
    TYPES,
    cycle_tests,
    paper_targets,
    parse_seeds,
    scenes_per_type,
)

#: A sweep pools at most this many seeds (each seed is one draw of the protocol's scenes).
MAX_SWEEP_SEEDS = 10_000
#: The robot configuration sections a grid may change.
SECTIONS = ("planning", "vision")
#: Keys the protocol fixes per trial (Table 2 runs two arms, Table 4 one and two).
FIXED_KEYS = {"planning.arms": "the protocol sets the number of arms per trial"}
#: ``[planning]`` keys the evaluation passes to the controller as its settings, and ``[vision]``
#: keys it passes to the vision pipeline: a grid value replaces the base configuration's.
SETTINGS_KEYS = frozenset(f.name for f in fields(HarvestSettings)) - {"arms"}
VISION_KEYS = frozenset({"segmentation", "threshold_mode"})
SWEEP_KEYS = frozenset(
    {"name", "base", "seeds", "targets", "scale", "cycle_repeats", "cycle_tests", "baseline"}
)


@dataclass(frozen=True)
class SweepSetting:
    """One point of the grid: the values it gives (section -> key -> value)."""

    name: str
    values: dict[str, dict[str, Any]]

    def label(self) -> str:
        """Every key and value, e.g. ``planning.under_push_mm=15``."""
        return ", ".join(
            f"{s}.{k}={_text(v)}" for s, kv in self.values.items() for k, v in kv.items()
        )


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file."""

    source: str
    name: str
    base: str
    seeds: list[int]
    targets: dict[GrowthType, int]
    cycle_repeats: int
    cycle_tests: list[tuple[int, int]] | None  # (arms, ripe) areas instead of the paper's list
    settings: list[SweepSetting]
    baseline: str  # the name of the setting the others are compared with

    def scenes_per_seed(self) -> int:
        """Growth-type scenes per setting and seed."""
        return sum(scenes_per_type(self.targets).values())

    def areas_per_seed(self) -> int:
        """Table 4 test areas per setting and seed."""
        if self.cycle_tests is not None:
            return len(self.cycle_tests)
        return len(cycle_tests(self.cycle_repeats))


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (ConfigurationError naming the file and the key)."""
    source = str(path)
    data = read_toml(path)
    _only(data, {"sweep", "grid"}, source, "")
    head = data.get("sweep", {})
    if not isinstance(head, dict):
        raise ConfigurationError("expected a table [sweep]", source=source, key="sweep")
    _only(head, SWEEP_KEYS, source, "sweep.")
    base = head.get("base", "harvestbot")
    if base not in CONFIGS:
        raise ConfigurationError(
            f"expected one of {sorted(CONFIGS)}, got {base!r}", source=source, key="sweep.base"
        )
    name = head.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise ConfigurationError("expected a non-empty string", source=source, key="sweep.name")
    grid = _grid(data.get("grid"), source)
    settings = _settings(grid)
    return Sweep(
        source=source,
        name=name,
        base=base,
        seeds=_seeds(head.get("seeds"), source),
        targets=_targets(head, source),
        cycle_repeats=_cycle_repeats(head.get("cycle_repeats", 1), source),
        cycle_tests=_cycle_tests(head, source),
        settings=settings,
        baseline=_baseline(head.get("baseline"), grid, settings, source),
    )


def setting_setup(
    sweep: Sweep, setting: SweepSetting, robot: RobotConfig
) -> tuple[RobotConfig, EvalConfig]:
    """The robot configuration and the evaluation configuration of one setting: the base
    configuration with the setting's values (the robot's sections validated again)."""
    dump = robot.model_dump()
    for section, kv in setting.values.items():
        dump[section] = {**dump[section], **kv}
    try:
        changed = RobotConfig.model_validate(dump)
    except ValidationError as e:
        err = describe_validation_error(e, sweep.source)
        raise ConfigurationError(
            f"{err} (setting {setting.name})", source=sweep.source, key=f"grid.{err.key}"
        ) from None
    base = CONFIGS[sweep.base]
    planning = setting.values.get("planning", {})
    vision = setting.values.get("vision", {})
    settings = replace(base.settings, **{k: v for k, v in planning.items() if k in SETTINGS_KEYS})
    config = EvalConfig(
        name=setting.name,
        description=f"{sweep.base} with {setting.label() or 'no change'}",
        settings=settings,
        segmentation=vision.get("segmentation", base.segmentation),
        threshold_mode=vision.get("threshold_mode", base.threshold_mode),
    )
    return changed, config


def _text(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def _only(table: dict[str, Any], allowed: set[str] | frozenset[str], source: str, at: str) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigurationError(
                f"unknown key (expected one of {', '.join(sorted(allowed))})",
                source=source,
                key=f"{at}{key}",
            )


def _grid(grid: Any, source: str) -> dict[str, dict[str, list[Any]]]:
    if grid is None:
        return {}
    if not isinstance(grid, dict):
        raise ConfigurationError("expected a table [grid]", source=source, key="grid")
    _only(grid, set(SECTIONS), source, "grid.")
    out: dict[str, dict[str, list[Any]]] = {}
    defaults = RobotConfig.model_fields
    for section, kv in grid.items():
        if not isinstance(kv, dict):
            raise ConfigurationError(
                f"expected a table [grid.{section}]", source=source, key=f"grid.{section}"
            )
        known = type(defaults[section].default).model_fields
        out[section] = {}
        for key, values in kv.items():
            where = f"grid.{section}.{key}"
            if key not in known:
                raise ConfigurationError(
                    f"unknown [{section}] key (expected one of {', '.join(sorted(known))})",
                    source=source,
                    key=where,
                )
            if f"{section}.{key}" in FIXED_KEYS:
                raise ConfigurationError(FIXED_KEYS[f"{section}.{key}"], source=source, key=where)
            listed = values if isinstance(values, list) else [values]
            if not listed:
                raise ConfigurationError("expected at least one value", source=source, key=where)
            if len(set(map(repr, listed))) != len(listed):
                raise ConfigurationError(
                    f"a value is repeated in {listed}", source=source, key=where
                )
            for v in listed:
                _check_value(section, key, v, source, where)
            out[section][key] = listed
    return out


def _check_value(section: str, key: str, value: Any, source: str, where: str) -> None:
    model = type(RobotConfig.model_fields[section].default)
    try:
        model.model_validate({key: value})
    except ValidationError as e:
        err = describe_validation_error(e, source)
        raise ConfigurationError(str(err).split(": ", 2)[-1], source=source, key=where) from None


def _settings(grid: dict[str, dict[str, list[Any]]]) -> list[SweepSetting]:
    axes = [(s, k, vs) for s, kv in grid.items() for k, vs in kv.items()]
    varying = [(s, k) for s, k, vs in axes if len(vs) > 1]
    out = []
    for combo in itertools.product(*(vs for _, _, vs in axes)):
        values: dict[str, dict[str, Any]] = {}
        for (s, k, _), v in zip(axes, combo, strict=True):
            values.setdefault(s, {})[k] = v
        name = ", ".join(f"{k}={_text(values[s][k])}" for s, k in varying) or "base"
        out.append(SweepSetting(name, values))
    return out


def _baseline(
    given: Any, grid: dict[str, dict[str, list[Any]]], settings: list[SweepSetting], source: str
) -> str:
    if given is None:
        return settings[0].name
    if not isinstance(given, dict):
        raise ConfigurationError(
            "expected a table like { planning = { key = value } }",
            source=source,
            key="sweep.baseline",
        )
    wanted = {s: {k: vs[0] for k, vs in kv.items()} for s, kv in grid.items()}
    for section, kv in given.items():
        at = f"sweep.baseline.{section}"
        if section not in grid or not isinstance(kv, dict):
            raise ConfigurationError(
                "expected a table of the grid's keys (a section the grid has)",
                source=source,
                key=at,
            )
        for key, value in kv.items():
            if key not in grid[section]:
                raise ConfigurationError("not a key of the grid", source=source, key=f"{at}.{key}")
            if value not in grid[section][key]:
                raise ConfigurationError(
                    f"{value!r} is not one of the grid's values {grid[section][key]}",
                    source=source,
                    key=f"{at}.{key}",
                )
            wanted[section][key] = value
    return next(s.name for s in settings if s.values == wanted)


def _seeds(value: Any, source: str) -> list[int]:
    key = "sweep.seeds"
    if value is None:
        raise ConfigurationError('required key is missing (e.g. "1-16")', source=source, key=key)
    if isinstance(value, str):
        try:
            return parse_seeds(value, key, MAX_SWEEP_SEEDS)
        except ConfigurationError as e:
            raise ConfigurationError(str(e).split(": ", 1)[-1], source=source, key=key) from None
    if (
        isinstance(value, list)
        and value
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)
    ):
        if len(set(value)) != len(value):
            raise ConfigurationError(f"a seed is repeated in {value}", source=source, key=key)
        return list(value)
    raise ConfigurationError(
        f'expected a range like "1-16" or a list of seeds, got {value!r}', source=source, key=key
    )


def _targets(head: dict[str, Any], source: str) -> dict[GrowthType, int]:
    if "targets" in head and "scale" in head:
        raise ConfigurationError(
            "give targets or scale, not both", source=source, key="sweep.targets"
        )
    if "scale" in head:
        scale = head["scale"]
        if not isinstance(scale, int | float) or isinstance(scale, bool) or not 0 < scale <= 10:
            raise ConfigurationError(
                f"expected a number in (0, 10], got {scale!r}", source=source, key="sweep.scale"
            )
        return paper_targets(float(scale))
    given = head.get("targets")
    if given is None:
        return paper_targets()
    if not isinstance(given, dict) or not given:
        raise ConfigurationError(
            "expected a table like { E = 20 }", source=source, key="sweep.targets"
        )
    names = {t.value: t for t in TYPES}
    out: dict[GrowthType, int] = {}
    for key, n in given.items():
        at = f"sweep.targets.{key}"
        if key not in names:
            raise ConfigurationError("expected a growth type A-E", source=source, key=at)
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= 10_000:
            raise ConfigurationError(
                f"expected a number of targets from 0 to 10000, got {n!r}", source=source, key=at
            )
        out[names[key]] = n
    return out


def _cycle_repeats(value: Any, source: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 100:
        raise ConfigurationError(
            f"expected a whole number from 0 to 100, got {value!r}",
            source=source,
            key="sweep.cycle_repeats",
        )
    return value


def _cycle_tests(head: dict[str, Any], source: str) -> list[tuple[int, int]] | None:
    key = "sweep.cycle_tests"
    given = head.get("cycle_tests")
    if given is None:
        return None
    if "cycle_repeats" in head:
        raise ConfigurationError(
            "give cycle_tests or cycle_repeats, not both", source=source, key=key
        )
    ok = isinstance(given, list) and all(
        isinstance(t, list)
        and len(t) == 2
        and t[0] in (1, 2)
        and isinstance(t[1], int)
        and not isinstance(t[1], bool)
        and 1 <= t[1] <= 12
        for t in given
    )
    if not ok:
        raise ConfigurationError(
            f"expected a list of [arms, ripe berries] with arms 1 or 2 and 1-12 berries, got "
            f"{given!r}",
            source=source,
            key=key,
        )
    return [(int(a), int(n)) for a, n in given]
