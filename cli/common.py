"""Argument parsing shared by the sub-commands."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from singularity_osc.models import RobotInfo, robot_names


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


def parse_numbers(text: str, option: str, count: int | None = None) -> np.ndarray:
    """``"0.1,-2,3e-1"`` -> array; a clear error names ``option``."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        raise CliError(
            f"{option} expects comma-separated numbers, got {text!r}"
        ) from None
    if not all(math.isfinite(x) for x in values):
        raise CliError(f"{option} values must be finite, got {text!r}")
    if count is not None and len(values) != count:
        raise CliError(f"{option} needs {count} values, got {len(values)}: {text!r}")
    return values


def _number(text, option: str, what: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise CliError(f"{option} expects {what}, got {text!r}") from None


def parse_positive(text, option: str) -> float:
    """A positive finite number; a ``CliError`` naming ``option`` otherwise."""
    value = _number(text, option, "a number")
    if not (math.isfinite(value) and value > 0):
        raise CliError(f"{option} must be a positive finite number, got {text!r}")
    return value


def parse_seconds(text, option: str) -> float:
    """A positive finite duration [s]; a ``CliError`` naming ``option``."""
    value = _number(text, option, "seconds")
    if not (math.isfinite(value) and value > 0):
        raise CliError(f"{option} must be a positive number of seconds, got {text!r}")
    return value


def parse_integer(text, option: str, minimum: int = 1) -> int:
    """An integer of at least ``minimum``; a ``CliError`` naming ``option``."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise CliError(f"{option} expects an integer, got {text!r}") from None
    if value < minimum:
        raise CliError(f"{option} must be at least {minimum}, got {text!r}")
    return value


def check_out_dir(out: Path) -> Path:
    """``out`` unless it exists and is not a folder (a ``CliError``)."""
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a folder")
    return out


def check_robot_name(name: str) -> str:
    if name not in robot_names():
        raise CliError(
            f"unknown robot {name!r}; choose from {', '.join(robot_names())}"
        )
    return name


def warn_outside_limits(info: RobotInfo, q: np.ndarray) -> None:
    """Prints one warning line per joint outside its position limits."""
    for i, joint in enumerate(info.joints):
        if not info.q_lower[i] <= q[i] <= info.q_upper[i]:
            print(
                f"warning: q[{i}] = {q[i]:.6g} is outside the limits of "
                f"{joint.name()} [{info.q_lower[i]:.6g}, {info.q_upper[i]:.6g}]",
                file=sys.stderr,
            )
