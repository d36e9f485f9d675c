"""The experiments of paper section 3 as typed scenario data (YAML).

A ``Scenario`` names the robot, its start posture, the task trajectory, the
controller's parameters and Drake's own config structs for the plant
(``MultibodyPlantConfig``, with the 1 ms time step), the simulator and the
visualization; ``diagrams.closed_loop.MakeClosedLoop`` turns it into a
Diagram. The shipped scenarios are ``scenarios/*.yaml`` next to this module
(reading notes section 7): ``panda_type1`` (Type 1), ``panda_type2`` (Type 2)
and ``puma_multi`` (one Type 1 and one Type 2 direction at a double zero).

Loading is layered as in Drake's ``hardware_sim``: the defaults of
``Scenario()``, then a file (or YAML text), then optional override text
(``--scenario-text`` on the command line), each read with
``yaml_load_typed(..., defaults=...)``, so a layer only names what it
changes. Keys are checked before each typed load, so that a misspelled key
is reported with its place and the closest known key.
"""

# No ``from __future__ import annotations``: ``yaml_load_typed`` reads the
# schema's ``dataclasses.fields(...).type``, which must be types, not strings.
import dataclasses
import difflib
import numbers
import re
import typing
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.visualization import VisualizationConfig

from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.osc import VARIANTS
from singularity_osc.core.trajectories import (
    Hold,
    Move,
    Return,
    Segment,
    Sinusoid,
    TaskTrajectory,
)
from singularity_osc.core.validation import is_finite_real
from singularity_osc.diagrams.controller import (
    ControllerParams,
    default_controller_params,
)
from singularity_osc.models import get_robot_spec, robot_names

SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"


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


def _default_visualization() -> VisualizationConfig:
    # The models have no collision geometry and the runs no contact: only
    # the illustration is published.
    return VisualizationConfig(
        publish_proximity=False, publish_contacts=False, publish_inertia=False
    )


@dataclasses.dataclass
class Scenario:
    """One experiment (schema of ``scenarios/*.yaml``).

    Attributes:
        name: the scenario's name (the shipped files are named after it).
        robot: a registered robot (``"panda"``, ``"puma560"``).
        q0: start posture: a name of the robot's ``named_poses`` or n numbers
            [rad]; the arm starts there at rest.
        duration: [s] simulated time, > 0 (the trajectory's final pose is
            held if it is shorter).
        trajectory: the task trajectory's segments, from the task pose at q0
            (empty: hold it).
        paper_joint: 1-based index of the joint whose torque the paper plots.
        tool_offset: [m] (3) the task point in the flange frame.
        controller: the variant, ``"paper"``, ``"plain"``, ``"damped"`` or
            ``"jparse"``.
        q_nominal: the null-space posture target (named pose or n numbers);
            None: the robot's nominal posture.
        controller_params: every parameter of the controller (a file names
            only the fields it changes, over the robot's defaults,
            ``default_controller_params(robot)``, which ``Scenario(robot=...)``
            fills in when it is not given).
        plant_config: the simulated plant (Drake's ``MultibodyPlantConfig``;
            its ``time_step`` must equal ``controller_params.control_period``).
        simulator_config: Drake's ``SimulatorConfig``.
        visualization: Drake's ``VisualizationConfig`` (used when a Meshcat
            is given).
        description: free text.
    """

    name: str | None = None
    robot: str | None = None
    q0: list[float] | str | None = None
    duration: float | None = None
    trajectory: list[TrajectorySegment] = dataclasses.field(default_factory=list)
    paper_joint: int | None = None
    tool_offset: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    controller: str = "paper"
    q_nominal: list[float] | str | None = None
    controller_params: ControllerParams | None = None
    plant_config: MultibodyPlantConfig = dataclasses.field(
        default_factory=lambda: MultibodyPlantConfig(time_step=CONTROL_PERIOD)
    )
    simulator_config: SimulatorConfig = dataclasses.field(
        default_factory=SimulatorConfig
    )
    visualization: VisualizationConfig = dataclasses.field(
        default_factory=_default_visualization
    )
    description: str = ""

    def __post_init__(self):
        if self.controller_params is None and self.robot in robot_names():
            self.controller_params = default_controller_params(self.robot)


# What a scenario file (after all layers) must give.
_REQUIRED = ("name", "robot", "q0", "duration", "trajectory", "paper_joint")


# --- key checks on the untyped YAML ------------------------------------------


def _schema_fields(cls: type) -> dict[str, object]:
    """Field name -> type of a dataclass or of a pydrake config struct."""
    if dataclasses.is_dataclass(cls):
        return typing.get_type_hints(cls)
    return {f.name: f.type for f in getattr(cls, "__fields__", ())}


def _nested_schema(field_type) -> type | None:
    for t in (field_type, *typing.get_args(field_type)):
        if isinstance(t, type) and (
            dataclasses.is_dataclass(t) or hasattr(t, "__fields__")
        ):
            return t
    return None


def _unknown_key(key, where: str, known: list[str]) -> ValueError:
    close = difflib.get_close_matches(str(key), known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ValueError(
        f"unknown key {key!r} in {where}{hint} (known keys: {', '.join(known)})"
    )


def _check_keys(mapping, cls: type, where: str) -> None:
    if not isinstance(mapping, dict):
        raise ValueError(f"{where} must be a mapping, got {mapping!r}")
    fields = _schema_fields(cls)
    for key, value in mapping.items():
        if key not in fields:
            raise _unknown_key(key, where, list(fields))
        nested = _nested_schema(fields[key])
        if nested is not None and value is not None:
            _check_keys(value, nested, f"{where}.{key}" if where != "" else key)


def _check_segments(segments) -> None:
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


def _check_raw(raw) -> None:
    """Checks one layer's keys (``trajectory`` segments by their type)."""
    if not isinstance(raw, dict):
        raise ValueError(f"the scenario must be a mapping of keys, got {raw!r}")
    top = {k: v for k, v in raw.items() if k != "trajectory"}
    fields = _schema_fields(Scenario)
    for key, value in top.items():
        if key not in fields:
            raise _unknown_key(key, "the scenario", list(fields))
        nested = _nested_schema(fields[key])
        if nested is not None and value is not None:
            _check_keys(value, nested, key)
    if "trajectory" in raw:
        _check_segments(raw["trajectory"])


# --- validation of the typed scenario ----------------------------------------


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


def tool_offset(scenario: Scenario) -> np.ndarray:
    """The tool offset [m] (3), checked."""
    offset = np.array(scenario.tool_offset, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(
            f"tool_offset must be 3 finite numbers [m], got {scenario.tool_offset!r}"
        )
    return offset


def check_variant(variant) -> str:
    if variant not in VARIANTS:
        raise ValueError(
            f"controller must be one of {', '.join(VARIANTS)}, got {variant!r}"
        )
    return variant


def validate_closed_loop_fields(scenario: Scenario) -> Scenario:
    """Checks what a closed loop needs: robot, q0, q_nominal, tool offset,
    variant, trajectory, controller parameters and the plant's time step."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"expected a Scenario, got {type(scenario).__name__}")
    if scenario.robot not in robot_names():
        raise ValueError(
            f"robot: unknown robot {scenario.robot!r}; choose from "
            f"{', '.join(robot_names())}"
        )
    if scenario.q0 is None:
        raise ValueError("missing key 'q0' in the scenario")
    initial_positions(scenario)
    nominal_positions(scenario)
    tool_offset(scenario)
    check_variant(scenario.controller)
    trajectory_segments(scenario)
    params = scenario.controller_params
    if not isinstance(params, ControllerParams):
        raise ValueError(
            "controller_params must be a ControllerParams, got "
            f"{type(params).__name__} (Scenario(robot=...) fills in the robot's "
            "defaults)"
        )
    params.__post_init__()
    step = scenario.plant_config.time_step
    if step != params.control_period:
        raise ValueError(
            f"plant_config.time_step ({step!r} s) must equal "
            f"controller_params.control_period ({params.control_period!r} s): the "
            "controller's periodic updates read the plant's sampled state"
        )
    return scenario


def validate_scenario(scenario: Scenario) -> Scenario:
    """Checks every field of ``scenario`` (returns it).

    Raises:
        ValueError: naming the field: a missing required field, unknown
            robot, unknown named pose, wrong number of joint values,
            non-positive duration, bad paper joint, tool offset, variant,
            trajectory segment or parameter.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"expected a Scenario, got {type(scenario).__name__}")
    for key in _REQUIRED:
        if getattr(scenario, key) in (None, []):
            raise ValueError(f"missing key {key!r} in the scenario")
    if not isinstance(scenario.name, str) or not scenario.name:
        raise ValueError(f"name must be a non-empty string, got {scenario.name!r}")
    validate_closed_loop_fields(scenario)
    n = len(get_robot_spec(scenario.robot).nominal_q)
    duration = scenario.duration
    if not is_finite_real(duration):
        raise ValueError(f"duration must be a finite number, got {duration!r}")
    if duration <= 0.0:
        raise ValueError(f"duration must be positive [s], got {duration!r}")
    p = scenario.paper_joint
    if isinstance(p, bool) or not isinstance(p, numbers.Integral) or not 1 <= p <= n:
        raise ValueError(
            f"paper_joint must be a joint number in 1..{n} (1-based), got {p!r}"
        )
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


def _raw_layer(source: str, **kwargs):
    """One layer's untyped YAML (``filename=`` or ``data=``), keys checked."""
    try:
        raw = yaml_load(**kwargs)
        if raw is None:
            raise ValueError("the scenario is empty")
        _check_raw(raw)
        return raw
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    except Exception as e:
        # The YAML parser's own errors (yaml.YAMLError) span several lines.
        if type(e).__module__.startswith("yaml"):
            message = " ".join(str(e).split())
            raise ValueError(f"{source}: invalid YAML: {message}") from None
        raise


def _layer(defaults: Scenario, source: str, raw, **kwargs) -> Scenario:
    """One layer (``filename=`` or ``data=``, already read as ``raw``) over
    ``defaults``."""
    try:
        return yaml_load_typed(schema=Scenario, defaults=defaults, **kwargs)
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


def LoadScenario(
    *,
    name: str | None = None,
    filename: str | Path | None = None,
    data: str | None = None,
    scenario_text: str | None = None,
) -> Scenario:
    """Loads and validates one scenario, in layers over ``Scenario(robot=R)``
    (the robot's controller defaults; R is the ``robot`` the layers name, the
    last one that does).

    Args:
        name: a shipped scenario (``scenario_names()``), or
        filename: a YAML file, or
        data: YAML text. Exactly one of the three.
        scenario_text: YAML text applied over it (e.g. ``"{duration: 2,
            controller_params: {classifier: {lambda_min: 0.03}}}"``).

    Raises:
        ValueError: with the file (``<data>`` or ``<scenario_text>``) and the
            key or field at fault: an unknown or missing key, a value of the
            wrong type, or a value ``validate_scenario`` rejects.
    """
    if sum(x is not None for x in (name, filename, data)) != 1:
        raise ValueError("LoadScenario needs exactly one of name, filename, data")
    if name is not None:
        filename = scenario_file(name)
    layers = []  # (source, raw, yaml_load keyword arguments)
    if filename is not None:
        filename = Path(filename)
        source = str(filename)
        if not filename.is_file():
            raise ValueError(f"{source}: no such scenario file")
        kwargs = {"filename": str(filename)}
    else:
        source = "<data>"
        if not data.strip():
            raise ValueError(f"{source}: the scenario is empty")
        kwargs = {"data": data}
    layers.append((source, _raw_layer(source, **kwargs), kwargs))
    if scenario_text is not None and scenario_text.strip():
        kwargs = {"data": scenario_text}
        layers.append(
            ("<scenario_text>", _raw_layer("<scenario_text>", **kwargs), kwargs)
        )
        source += " with <scenario_text>"
    robots = [raw["robot"] for _, raw, _ in layers if raw.get("robot") is not None]
    scenario = Scenario(robot=robots[-1] if robots else None)
    for layer_source, raw, kwargs in layers:
        scenario = _layer(scenario, layer_source, raw, **kwargs)
    try:
        return validate_scenario(scenario)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None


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
