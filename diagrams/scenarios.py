"""The experiments of paper section 3 as typed scenario data (YAML).

A scenario names the robot, its start posture, the task trajectory and the
controller's parameter overrides; ``MakeSimulation`` (``diagrams.simulation``)
turns it into a Diagram. The shipped scenarios are ``scenarios/*.yaml`` next to
this module (reading notes section 7):

- ``panda_type1``: straight-line goals outside the workspace (Type 1);
- ``panda_type2``: a +-Y sinusoid from a Type 2 singularity;
- ``puma_multi``: one Type 1 and one Type 2 direction at a degenerate double
  zero singular value.

The files are loaded with ``pydrake.common.yaml.yaml_load_typed`` into the
plain ``@dataclass`` schema classes below (``yaml_load_typed`` assigns fields
one by one, so it cannot fill frozen dataclasses: it raises
``FrozenInstanceError``). The controller parameter overrides use schema twins
of the frozen parameter classes, generated from their fields with every field
optional, and are converted back with ``controller_params``. Keys are checked
before the typed load, so that a misspelled key is reported with its place in
the file and the closest known key.

Example (``trajectory`` segments are the ``core.trajectories`` segments):

.. code-block:: yaml

    name: example
    robot: panda
    q0: ready                 # a named pose of the robot, or n numbers [rad]
    tool_offset: [0, 0, 0]    # [m] task point in the flange frame
    duration: 4.0             # [s]
    controller: paper         # paper | plain | damped
    paper_joint: 4            # 1-based joint whose torque is plotted
    trajectory:
    - {type: move, offset: [0.1, 0, 0], duration: 2.0}
    - {type: hold, duration: 2.0}
    controller_params:
      classifier: {lambda_min: 0.05}
"""

# No ``from __future__ import annotations``: ``yaml_load_typed`` reads the
# schema's ``dataclasses.fields(...).type``, which must be types, not strings.
import dataclasses
import difflib
import functools
import numbers
import re
import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed

from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.osc import VARIANTS, OscParams
from singularity_osc.core.strategies import Type1Params, Type2Params
from singularity_osc.core.task_control import ExitTransitionParams, TaskGains
from singularity_osc.core.trajectories import (
    Hold,
    Move,
    Return,
    Segment,
    Sinusoid,
    TaskTrajectory,
)
from singularity_osc.core.validation import is_finite_real
from singularity_osc.diagrams.controller import ControllerParams
from singularity_osc.models import get_robot_spec, robot_names

SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"

# Parameter group (a field of ControllerParams) -> its frozen class.
PARAMETER_GROUPS: dict[str, type] = {
    "classifier": ClassifierParams,
    "type1": Type1Params,
    "type2": Type2Params,
    "task_gains": TaskGains,
    "exit_transition": ExitTransitionParams,
    "osc": OscParams,
}


@functools.cache
def _overrides_schema(cls: type) -> type:
    """A plain dataclass with ``cls``'s fields, each ``T | None = None``
    (nested dataclass fields get their own twin)."""
    hints = typing.get_type_hints(cls)
    fields = []
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            t = _overrides_schema(t)
        fields.append((f.name, t | None, dataclasses.field(default=None)))
    return dataclasses.make_dataclass(f"{cls.__name__}Overrides", fields)


ControllerOverrides = dataclasses.make_dataclass(
    "ControllerOverrides",
    [
        (name, _overrides_schema(cls) | None, dataclasses.field(default=None))
        for name, cls in PARAMETER_GROUPS.items()
    ],
)
ControllerOverrides.__doc__ = (
    "Controller parameter overrides, one optional mapping per group of "
    "``ControllerParams`` (``classifier``, ``type1``, ``type2``, "
    "``task_gains``, ``exit_transition``, ``osc``); field names as in the "
    "parameter dataclasses; unset fields keep their defaults."
)


@dataclasses.dataclass
class TrajectorySegment:
    """One trajectory segment (schema). ``type`` selects the segment and the
    keys it takes (``core.trajectories``):

    - ``move``: ``duration`` [s], ``offset`` [m] (3, world, default 0),
      ``rotation_axis`` (3, world), ``rotation_angle`` [rad] (default 0);
    - ``hold``: ``duration``;
    - ``sinusoid``: ``amplitude`` [m] (3, world), ``period`` [s], ``cycles``
      (default 1), ``ramp`` [s] (default a quarter period);
    - ``return``: ``duration``.
    """

    type: str | None = None
    duration: float | None = None
    offset: list[float] | None = None
    rotation_axis: list[float] | None = None
    rotation_angle: float | None = None
    amplitude: list[float] | None = None
    period: float | None = None
    cycles: int | None = None
    ramp: float | None = None


# type -> (segment class, required keys, optional keys)
_SEGMENT_TYPES: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    "move": (Move, ("duration",), ("offset", "rotation_axis", "rotation_angle")),
    "hold": (Hold, ("duration",), ()),
    "sinusoid": (Sinusoid, ("amplitude", "period"), ("cycles", "ramp")),
    "return": (Return, ("duration",), ()),
}


@dataclasses.dataclass
class Scenario:
    """One experiment (schema of ``scenarios/*.yaml``).

    Attributes:
        name: the scenario's name (the shipped files are named after it).
        robot: a registered robot (``"panda"``, ``"puma560"``).
        q0: start posture: a name of the robot's ``named_poses`` or n numbers
            [rad].
        duration: [s] simulated time, > 0 (the trajectory's final pose is
            held if it is shorter).
        trajectory: the task trajectory's segments, from the task pose at q0.
        paper_joint: 1-based index of the joint whose torque the paper plots.
        tool_offset: [m] (3) the task point in the flange frame.
        controller: default variant, ``"paper"``, ``"plain"`` or ``"damped"``.
        q_nominal: the null-space posture target (named pose or n numbers);
            None: the robot's nominal posture.
        controller_params: ``ControllerOverrides``.
        description: free text.
    """

    name: str | None = None
    robot: str | None = None
    q0: list[float] | str | None = None
    duration: float | None = None
    trajectory: list[TrajectorySegment] | None = None
    paper_joint: int | None = None
    tool_offset: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    controller: str = "paper"
    q_nominal: list[float] | str | None = None
    controller_params: ControllerOverrides = dataclasses.field(
        default_factory=ControllerOverrides
    )
    description: str = ""


_REQUIRED = ("name", "robot", "q0", "duration", "trajectory", "paper_joint")


# --- key checks on the untyped YAML ------------------------------------------


def _field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _unknown_key(key, where: str, known: list[str]) -> ValueError:
    close = difflib.get_close_matches(str(key), known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ValueError(
        f"unknown key {key!r} in {where}{hint} (known keys: {', '.join(known)})"
    )


def _check_keys(mapping, cls: type, where: str) -> None:
    if not isinstance(mapping, dict):
        raise ValueError(f"{where} must be a mapping, got {mapping!r}")
    known = _field_names(cls)
    hints = typing.get_type_hints(cls)
    for key, value in mapping.items():
        if key not in known:
            raise _unknown_key(key, where, known)
        nested = [a for a in typing.get_args(hints[key]) if dataclasses.is_dataclass(a)]
        if nested and value is not None:
            _check_keys(value, nested[0], f"{where}.{key}")


def _check_raw(raw) -> None:
    if not isinstance(raw, dict):
        raise ValueError(f"the scenario must be a mapping of keys, got {raw!r}")
    _check_keys(
        {k: v for k, v in raw.items() if k not in ("trajectory", "controller_params")},
        Scenario,
        "the scenario",
    )
    for key in _REQUIRED:
        if raw.get(key) is None:
            raise ValueError(f"missing key {key!r} in the scenario")
    params = raw.get("controller_params")
    if params is not None:
        _check_keys(params, ControllerOverrides, "controller_params")
    segments = raw["trajectory"]
    if not isinstance(segments, list) or not segments:
        raise ValueError(
            f"'trajectory' must be a non-empty list of segments, got {segments!r}"
        )
    for i, seg in enumerate(segments):
        where = f"trajectory[{i}]"
        if not isinstance(seg, dict):
            raise ValueError(f"{where} must be a mapping, got {seg!r}")
        if seg.get("type") is None:
            raise ValueError(f"missing key 'type' in {where}")
        kind = seg["type"]
        if kind not in _SEGMENT_TYPES:
            raise ValueError(
                f"{where}: unknown segment type {kind!r}; choose from "
                f"{', '.join(_SEGMENT_TYPES)}"
            )
        _, required, optional = _SEGMENT_TYPES[kind]
        known = ["type", *required, *optional]
        for key in seg:
            if key not in known:
                raise _unknown_key(key, f"{where} ({kind})", known)
        for key in required:
            if seg.get(key) is None:
                raise ValueError(f"missing key {key!r} in {where} ({kind})")


# --- validation of the typed scenario ----------------------------------------


def _finite_number(name: str, value) -> float:
    if not is_finite_real(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _joint_values(scenario: Scenario, name: str, value) -> np.ndarray:
    spec = get_robot_spec(scenario.robot)
    n = len(spec.nominal_q)
    if isinstance(value, str):
        if value not in spec.named_poses:
            raise ValueError(
                f"{name}: unknown named pose {value!r} of robot {scenario.robot!r}; "
                f"choose from {', '.join(sorted(spec.named_poses))}"
            )
        return np.array(spec.named_poses[value], dtype=float)
    q = np.array(value, dtype=float)
    if q.shape != (n,):
        raise ValueError(
            f"{name} must be a named pose or {n} numbers for robot "
            f"{scenario.robot!r}, got {len(q)} numbers"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return q


def initial_positions(scenario: Scenario) -> np.ndarray:
    """``q0`` [rad] (n): the named pose looked up, or the numbers given."""
    return _joint_values(scenario, "q0", scenario.q0)


def nominal_positions(scenario: Scenario) -> np.ndarray | None:
    """The posture target ``q_nominal`` [rad] (n), or None (robot default)."""
    if scenario.q_nominal is None:
        return None
    return _joint_values(scenario, "q_nominal", scenario.q_nominal)


def trajectory_segments(scenario: Scenario) -> list[Segment]:
    """The scenario's segments as ``core.trajectories`` objects (validated)."""
    segments = []
    for i, seg in enumerate(scenario.trajectory or ()):
        if seg.type not in _SEGMENT_TYPES:
            raise ValueError(
                f"trajectory[{i}]: unknown segment type {seg.type!r}; choose from "
                f"{', '.join(_SEGMENT_TYPES)}"
            )
        cls, required, optional = _SEGMENT_TYPES[seg.type]
        kwargs = {}
        for key in (*required, *optional):
            value = getattr(seg, key)
            if value is None and key in required:
                raise ValueError(f"missing key {key!r} in trajectory[{i}] ({seg.type})")
            if value is not None:
                kwargs[key] = value
        extra = [
            f.name
            for f in dataclasses.fields(seg)
            if f.name not in ("type", *required, *optional)
            and getattr(seg, f.name) is not None
        ]
        if extra:
            raise ValueError(
                f"trajectory[{i}] ({seg.type}) does not take {', '.join(extra)}"
            )
        try:
            segments.append(cls(**kwargs))
        except ValueError as e:
            raise ValueError(f"trajectory[{i}] ({seg.type}): {e}") from None
    return segments


def MakeTaskTrajectory(scenario: Scenario, X0) -> TaskTrajectory:
    """The scenario's ``TaskTrajectory`` from the task pose ``X0`` at q0."""
    return TaskTrajectory(X0, trajectory_segments(scenario))


def _apply_overrides(default, overrides):
    changes = {}
    for f in dataclasses.fields(overrides):
        value = getattr(overrides, f.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            value = _apply_overrides(getattr(default, f.name), value)
        changes[f.name] = value
    return dataclasses.replace(default, **changes)


def controller_params(scenario: Scenario) -> ControllerParams:
    """``ControllerParams`` with the scenario's overrides applied (each
    parameter class validates its fields: ValueError naming the field)."""
    params = ControllerParams()
    overrides = scenario.controller_params
    if overrides is None:
        return params
    changes = {}
    for group in PARAMETER_GROUPS:
        group_overrides = getattr(overrides, group)
        if group_overrides is not None:
            try:
                changes[group] = _apply_overrides(
                    getattr(params, group), group_overrides
                )
            except ValueError as e:
                raise ValueError(f"controller_params.{group}: {e}") from None
    return dataclasses.replace(params, **changes)


def validate_scenario(scenario: Scenario) -> Scenario:
    """Checks every field of ``scenario`` (returns it).

    Raises:
        ValueError: naming the field: a missing required field, unknown
            robot, unknown named pose, wrong number of joint values,
            non-positive duration, bad paper joint, tool offset, variant,
            trajectory segment or parameter override.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"expected a Scenario, got {type(scenario).__name__}")
    for key in _REQUIRED:
        if getattr(scenario, key) is None:
            raise ValueError(f"missing key {key!r} in the scenario")
    if not isinstance(scenario.name, str) or not scenario.name:
        raise ValueError(f"name must be a non-empty string, got {scenario.name!r}")
    if scenario.robot not in robot_names():
        raise ValueError(
            f"robot: unknown robot {scenario.robot!r}; choose from "
            f"{', '.join(robot_names())}"
        )
    n = len(get_robot_spec(scenario.robot).nominal_q)
    initial_positions(scenario)
    nominal_positions(scenario)
    duration = _finite_number("duration", scenario.duration)
    if duration <= 0.0:
        raise ValueError(f"duration must be positive [s], got {scenario.duration!r}")
    p = scenario.paper_joint
    if isinstance(p, bool) or not isinstance(p, numbers.Integral) or not 1 <= p <= n:
        raise ValueError(
            f"paper_joint must be a joint number in 1..{n} (1-based), got {p!r}"
        )
    offset = np.array(scenario.tool_offset, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(
            f"tool_offset must be 3 finite numbers [m], got {scenario.tool_offset!r}"
        )
    if scenario.controller not in VARIANTS:
        raise ValueError(
            f"controller must be one of {', '.join(VARIANTS)}, got "
            f"{scenario.controller!r}"
        )
    if not scenario.trajectory:
        raise ValueError("trajectory must hold at least one segment")
    trajectory_segments(scenario)
    controller_params(scenario)
    return scenario


# --- loading ------------------------------------------------------------------


def scenario_names() -> list[str]:
    """Names of the shipped scenarios (``scenarios/*.yaml``), sorted."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))


def scenario_file(name: str) -> Path:
    """The shipped YAML file of scenario ``name``."""
    names = scenario_names()
    if name not in names:
        raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(names)}")
    return SCENARIOS_DIR / f"{name}.yaml"


def LoadScenario(
    *,
    name: str | None = None,
    filename: str | Path | None = None,
    data: str | None = None,
) -> Scenario:
    """Loads and validates one scenario.

    Args:
        name: a shipped scenario (``scenario_names()``), or
        filename: a YAML file, or
        data: YAML text. Exactly one of the three.

    Raises:
        ValueError: with the file (or ``<data>``) and the key or field at
            fault: an unknown or missing key, a value of the wrong type, or
            a value ``validate_scenario`` rejects.
    """
    if sum(x is not None for x in (name, filename, data)) != 1:
        raise ValueError("LoadScenario needs exactly one of name, filename, data")
    if name is not None:
        filename = scenario_file(name)
    if filename is not None:
        filename = Path(filename)
        source = str(filename)
        if not filename.is_file():
            raise ValueError(f"{source}: no such scenario file")
        kwargs = {"filename": str(filename)}
    else:
        source = "<data>"
        kwargs = {"data": data}
    if data is not None and not data.strip():
        raise ValueError(f"{source}: the scenario is empty")
    raw = None
    try:
        raw = yaml_load(**kwargs)
        if raw is None:
            raise ValueError("the scenario is empty")
        _check_raw(raw)
        scenario = yaml_load_typed(schema=Scenario, **kwargs)
        return validate_scenario(scenario)
    except (RuntimeError, ValueError, TypeError) as e:
        # yaml_load_typed raises RuntimeError for type mismatches (naming the
        # key) and ValueError for unconvertible numbers (not naming it: look
        # the offending string up in the raw data).
        message = str(e)
        bad = _UNCONVERTIBLE.match(message)
        path = _find_string(raw, bad.group(1)) if bad else None
        if path is not None:
            message = f"{path} must be a number, got {bad.group(1)!r}"
        raise ValueError(f"{source}: {message}") from None
    except Exception as e:
        # The YAML parser's own errors (yaml.YAMLError) span several lines.
        if type(e).__module__.startswith("yaml"):
            message = " ".join(str(e).split())
            raise ValueError(f"{source}: invalid YAML: {message}") from None
        raise


_UNCONVERTIBLE = re.compile(r"could not convert string to float: '(.*)'$")


def _find_string(raw, text: str, path: str = "") -> str | None:
    """The key path of the first string value ``text`` in ``raw``."""
    if isinstance(raw, dict):
        items = ((f"{path}.{k}" if path else str(k), v) for k, v in raw.items())
    elif isinstance(raw, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(raw))
    else:
        return path if raw == text else None
    for sub_path, value in items:
        found = _find_string(value, text, sub_path)
        if found is not None:
            return found
    return None
