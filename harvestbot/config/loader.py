"""Loading and checking the TOML configuration, with one clear line per problem."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import file_kind

ModelT = TypeVar("ModelT", bound=BaseModel)

#: The simulated robot, used when no --config is given.
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "fixtures" / "config" / "sim.toml"


def describe_validation_error(error: ValidationError, source: str) -> ConfigurationError:
    """Turn pydantic's report into a ConfigurationError naming the first bad key path.

    The message names the key path, the offending value and what is allowed; further problems
    are counted, not listed, so the user sees one line.
    """
    problems = error.errors(include_url=False)
    first = problems[0]
    loc = ".".join(str(p) for p in first["loc"]) or "<top level>"
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key (not allowed here)"
    elif first["type"] == "missing":
        msg = "required key is missing"
    value = first.get("input")
    got = ""
    if first["type"] not in ("missing",) and not isinstance(value, dict):
        got = f" (got {value!r})"
    more = f" [and {len(problems) - 1} more problem(s)]" if len(problems) > 1 else ""
    return ConfigurationError(f"{msg}{got}{more}", source=source, key=loc)


def validate_mapping(model: type[ModelT], data: Any, source: str) -> ModelT:
    """Validate already-parsed data against a model, raising ConfigurationError on failure."""
    if not isinstance(data, dict):
        raise ConfigurationError(
            f"expected a table/mapping at the top level, got {type(data).__name__}", source=source
        )
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise describe_validation_error(e, source) from None


def read_text_file(path: str | Path, expected: str) -> str:
    """The text of a data file; ConfigurationError naming the file when it is missing, not a
    file, unreadable, not UTF-8 or empty (``expected`` says what it should hold)."""
    p = Path(path)
    source = str(p)
    if not p.exists():
        raise ConfigurationError("file not found", source=source)
    if not p.is_file():
        raise ConfigurationError("not a regular file", source=source)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        kind = file_kind(p) or "not UTF-8 text"
        raise ConfigurationError(
            f"expected {expected}; {p.name} is {kind}", source=source
        ) from None
    except OSError as e:
        raise ConfigurationError(f"cannot read: {e}", source=source) from None
    if not text.strip():
        raise ConfigurationError(f"file is empty (expected {expected})", source=source)
    return text


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, raising ConfigurationError for a missing, unreadable or bad file."""
    source = str(path)
    text = read_text_file(path, "TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigurationError(f"not valid TOML: {e}", source=source) from None


def load_config(path: str | Path | None = None) -> RobotConfig:
    """Load and validate the robot configuration (the simulated robot when ``path`` is None)."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    return validate_mapping(RobotConfig, read_toml(p), str(p))
