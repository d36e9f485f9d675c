"""The Type 1 and Type 2 strategies (paper sections 2.2.2-2.2.3) as systems.

Both read the classification and the normal task command and hand
``OscTorque`` one velocity task in the singular joint space (``SjsTask``)
per singular direction that they have a share in: the outputs are tuples
with one entry per corner of the ``TickClassification`` (in its order), each
a tuple with one ``SjsTask`` or None per direction of that corner (None:
the strategy has no share in it, or the corner has no share in the torque).
A direction in the band around ``d_min`` gets both, blended by its Type 1
share (``core.strategies.strategy_gamma``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    LeafSystem,
    State,
    ValueProducer,
)

from singularity_osc.core.classification_blend import TickClassification
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.singular_directions import NUM_TASK_DIRECTIONS
from singularity_osc.core.strategies import (
    Type1Params,
    Type2Params,
    blended_type1_task,
    rotation_direction,
    type2_side,
    type2_task,
)
from singularity_osc.core.validation import require_positive
from singularity_osc.systems.validation import (
    eval_finite,
    eval_robot_quantities,
    eval_typed,
)


class _StrategyBase(LeafSystem):
    """Ports shared by both strategies; subclasses compute the tasks."""

    _label: str

    def __init__(self, num_joints: int):
        super().__init__()
        self._n = int(num_joints)
        self._robot_quantities = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self._classification = self.DeclareAbstractInputPort(
            "classification", AbstractValue.Make(object())
        )
        self._task_command = self.DeclareVectorInputPort("task_command", 6)

    def _declare_outputs(self, extra_prerequisites=()):
        inputs = {
            self._robot_quantities.ticket(),
            self._classification.ticket(),
            self._task_command.ticket(),
            *extra_prerequisites,
        }
        # One cache entry, so that the tasks are computed once for all outputs.
        self._tasks_entry = self.DeclareCacheEntry(
            f"{self._label}_tasks",
            ValueProducer(
                allocate=AbstractValue.Make(()).Clone, calc=self._calc_tasks_value
            ),
            prerequisites_of_calc=inputs,
        )
        tasks_only = {self._tasks_entry.ticket()}
        self._tasks = self.DeclareAbstractOutputPort(
            f"{self._label}_tasks",
            lambda: AbstractValue.Make(()),
            lambda c, v: v.set_value(self._tasks_entry.Eval(c)[0]),
            prerequisites_of_calc=tasks_only,
        )
        self._active = self.DeclareVectorOutputPort(
            f"{self._label}_active",
            NUM_TASK_DIRECTIONS,
            lambda c, o: o.SetFromVector(self._primary(c, share=True)),
            prerequisites_of_calc=tasks_only,
        )
        self._eta = self.DeclareVectorOutputPort(
            f"{self._label}_eta",
            NUM_TASK_DIRECTIONS,
            lambda c, o: o.SetFromVector(self._primary(c, share=False)),
            prerequisites_of_calc=tasks_only,
        )

    def get_input_port_robot_quantities(self):
        return self._robot_quantities

    def get_input_port_classification(self):
        return self._classification

    def get_input_port_task_command(self):
        return self._task_command

    def get_output_port_tasks(self):
        return self._tasks

    def get_output_port_active(self):
        return self._active

    def get_output_port_eta(self):
        return self._eta

    def _share(self, type1_share: float) -> float:
        """This strategy's share of a direction's value."""
        raise NotImplementedError

    def _primary(self, context: Context, share: bool) -> np.ndarray:
        """Per slot of the primary corner: this strategy's part of the
        direction's command (weight x its share), or its eta."""
        tasks, tick = self._tasks_entry.Eval(context)
        out = np.zeros(NUM_TASK_DIRECTIONS)
        if tick is None or not tasks:
            return out
        corner = tick.corners[tick.primary]
        for i, (d, task) in enumerate(
            zip(corner.directions, tasks[tick.primary], strict=True)
        ):
            if task is not None:
                out[d.slot] = (
                    corner.weights[i] * self._share(corner.type1_shares[i])
                    if share
                    else task.eta
                )
        return out

    def _read(self, context: Context):
        rq = eval_robot_quantities(self._robot_quantities, context, self._n)
        F_star = eval_finite(self._task_command, context)
        tick = eval_typed(
            self._classification, context, TickClassification, "a TickClassification"
        )
        return rq, F_star, tick

    def _calc_tasks_value(self, context: Context, value: AbstractValue) -> None:
        rq, F_star, tick = self._read(context)
        if not tick.in_neighbourhood:
            value.set_value(((), tick))
            return
        value.set_value((self._compute_tasks(context, rq, F_star, tick), tick))


class Type1Strategy(_StrategyBase):
    """Controls the singular value's rate along each Type 1 direction
    (eqs. 15-18, ``core.strategies.blended_type1_task``).

    .. pydrake_system::

        name: Type1Strategy
        input_ports:
        - robot_quantities
        - classification
        - task_command
        output_ports:
        - type1_tasks
        - type1_active
        - type1_eta

    Ports:
        robot_quantities: abstract ``RobotQuantities``.
        classification: abstract ``TickClassification`` of
            ``SingularityClassifier``.
        task_command: (6) the normal unit-mass task command F* ``[v; w]``
            (``TaskCommand.task_command``: the task's intent, not the exit
            command).
        type1_tasks: abstract tuple (per corner) of tuples (per direction)
            of ``SjsTask`` or None (module docstring).
        type1_active: (6) per slot of the primary classification, the Type
            1 strategy's part of the direction's command: its weight w times
            its Type 1 share (0 where it has none).
        type1_eta: (6) per slot, the speed scale eta_i (eq. 17 / 18).

    Stateless; every output has direct feedthrough from the three inputs.

    Args:
        num_joints: n.
        params: ``Type1Params`` (speeds, blending, gain, crossing rule).
        q_lower, q_upper: [rad] (n) the joint limits, for
            ``Type1Params.crossing = "headroom"``; required then.
        q_nominal: [rad] (n) the posture target of the null-space task (the
            one ``OscTorque`` is given), for ``crossing = "posture"`` (the
            default); required then.
    """

    _label = "type1"

    def __init__(
        self,
        num_joints: int,
        params: Type1Params | None = None,
        q_lower=None,
        q_upper=None,
        q_nominal=None,
    ):
        super().__init__(num_joints)
        self._params = params if params is not None else Type1Params()
        if not isinstance(self._params, Type1Params):
            raise ValueError("Type1Strategy: params must be Type1Params")
        self._q_lower = self._q_upper = self._q_nominal = None
        if q_lower is not None or q_upper is not None:
            self._q_lower = _joint_vector("q_lower", q_lower, self._n)
            self._q_upper = _joint_vector("q_upper", q_upper, self._n)
            if not np.all(self._q_lower < self._q_upper):
                raise ValueError("Type1Strategy: q_lower must be below q_upper")
        elif self._params.crossing == "headroom":
            raise ValueError(
                'Type1Strategy: Type1Params.crossing = "headroom" needs the '
                "joint limits q_lower and q_upper"
            )
        if q_nominal is not None:
            self._q_nominal = _joint_vector("q_nominal", q_nominal, self._n)
        elif self._params.crossing == "posture":
            raise ValueError(
                'Type1Strategy: Type1Params.crossing = "posture" needs q_nominal '
                "(the posture target of the null-space task)"
            )
        self._declare_outputs()

    def _share(self, type1_share: float) -> float:
        return type1_share

    def _compute_tasks(self, context, rq, F_star, tick):
        out = []
        for corner in tick.corners:
            tasks = [None] * len(corner.directions)
            if corner.share > 0.0:
                for i, d in enumerate(corner.directions):
                    if corner.type1_shares[i] > 0.0:
                        tasks[i] = blended_type1_task(
                            d,
                            params=self._params,
                            F_star=F_star,
                            qd=rq.v,
                            A_inv=rq.A_inv,
                            N_ns=corner.split.N_ns,
                            H=rq.H,
                            lambda_min=corner.classification.lambda_min,
                            q=rq.q,
                            q_lower=self._q_lower,
                            q_upper=self._q_upper,
                            q_nominal=self._q_nominal,
                        )
            out.append(tuple(tasks))
        return tuple(out)


class Type2Strategy(_StrategyBase):
    """Rotates each Type 2 singular direction away from the task (eq. 19,
    ``core.strategies.type2_task``).

    .. pydrake_system::

        name: Type2Strategy
        input_ports:
        - robot_quantities
        - classification
        - task_command
        output_ports:
        - type2_tasks
        - type2_active
        - type2_eta

    Ports: as ``Type1Strategy`` (``type2_active``: weight times the Type 2
    share, ``1 -`` the Type 1 share; ``type2_eta``: the blend of eq. 19).

    The side of each rotation is sign(F*_s) away from sigma = 0 and
    continues last tick's rotation at sigma = 0, blended in between
    (``core.strategies.type2_side``), so that it does not reverse each time
    ``F*_s`` changes sign there. The memory is discrete state: the sum over
    last tick's Type 2 tasks of corner share x Type 2 share x committed side
    x unit rotation direction (n), stored by a periodic unrestricted update at
    ``control_period`` (in the phase of a discrete plant's step, see
    ``SingularityClassifier``); the outputs of a tick read last tick's.

    Args:
        num_joints: n.
        params: ``Type2Params``.
        control_period: [s] period of the memory update.
    """

    _label = "type2"

    def __init__(
        self,
        num_joints: int,
        params: Type2Params | None = None,
        control_period: float = CONTROL_PERIOD,
    ):
        super().__init__(num_joints)
        require_positive("Type2Strategy", "control_period", control_period)
        self._params = params if params is not None else Type2Params()
        self._rotation = self.DeclareDiscreteState(self._n)
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        self._declare_outputs((self.discrete_state_ticket(self._rotation),))

    def _share(self, type1_share: float) -> float:
        return 1.0 - type1_share

    def _compute_tasks(self, context, rq, F_star, tick):
        previous = context.get_discrete_state(self._rotation).value()
        out = []
        for corner in tick.corners:
            tasks = [None] * len(corner.directions)
            if corner.share > 0.0:
                for i, d in enumerate(corner.directions):
                    if corner.type1_shares[i] < 1.0:
                        rotation = rotation_direction(d, rq.A_inv, corner.split.N_ns)
                        side = type2_side(d, F_star, rotation, previous, self._params)
                        tasks[i] = type2_task(
                            d,
                            F_star=F_star,
                            qd=rq.v,
                            rotation=rotation,
                            side=side.applied,
                            committed_side=side.committed,
                            params=self._params,
                        )
            out.append(tuple(tasks))
        return tuple(out)

    def _update(self, context: Context, state: State) -> None:
        tasks, tick = self._tasks_entry.Eval(context)
        rotation = np.zeros(self._n)
        for corner, corner_tasks in zip(tick.corners, tasks, strict=False):
            for i, task in enumerate(corner_tasks):
                if task is None:
                    continue
                rotation += (
                    corner.share
                    * (1.0 - corner.type1_shares[i])
                    * task.committed_side
                    * task.rotation
                )
        state.get_mutable_discrete_state(self._rotation).SetFromVector(rotation)


def _joint_vector(name: str, value, n: int) -> np.ndarray:
    x = np.asarray(value, dtype=float)
    if x.shape != (n,) or not np.all(np.isfinite(x)):
        raise ValueError(f"Type1Strategy: {name} must be {n} finite numbers [rad]")
    return x
