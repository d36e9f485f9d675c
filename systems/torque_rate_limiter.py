"""The torque-rate limiter (``core.rate_limit``) as a system of its own."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    LeafSystem,
    State,
    ValueProducer,
)

from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.rate_limit import limit_rate
from singularity_osc.core.validation import require_positive, require_positive_vector
from singularity_osc.systems.last_applied import after_tick, last_applied
from singularity_osc.systems.validation import eval_finite


class TorqueRateLimiter(LeafSystem):
    """Clamps each joint torque to the last applied one +- ``max_rate dt``.

    .. pydrake_system::

        name: TorqueRateLimiter
        input_ports:
        - torque_command
        - applied_actuation (optional)
        output_ports:
        - actuation
        - rate_limited

    Ports:
        torque_command: (n) [N m] the controller's command.
        applied_actuation: (n) [N m] the torque applied at the last tick: a
            discrete ``MultibodyPlant``'s ``get_net_actuation_output_port()``
            (it reports the actuation of its last step), as libfranka's
            ``limitRate`` uses the robot's last commanded torque.
            Unconnected: this system's own output of the last tick.
        actuation: (n) [N m] the command, clamped to ``applied_actuation``
            +- ``max_rate * control_period``; the command itself at the first
            tick (the robot holds itself when a controller takes over).
        rate_limited: (n) 1.0 for each joint clamped at this tick, else 0.

    Both outputs have direct feedthrough from both inputs. The state is
    whether the first tick is past and the last output, set by a periodic
    unrestricted update (in the phase of a discrete plant's step, see
    ``SingularityClassifier``).

    Args:
        max_rate: [N m/s] per joint (``RobotInfo.torque_rate_limit``).
        control_period: [s].
    """

    def __init__(self, max_rate, control_period: float = CONTROL_PERIOD):
        super().__init__()
        max_rate = require_positive_vector(
            "TorqueRateLimiter", "max_rate [N m/s]", max_rate
        )
        require_positive("TorqueRateLimiter", "control_period", control_period)
        n = len(max_rate)
        self._step = max_rate * control_period
        self._command = self.DeclareVectorInputPort("torque_command", n)
        self._applied = self.DeclareVectorInputPort("applied_actuation", n)
        # [started, last output (n)]
        self._state = self.DeclareDiscreteState(1 + n)
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        tickets = {
            self._command.ticket(),
            self._applied.ticket(),
            self.discrete_state_ticket(self._state),
        }
        self._limited = self.DeclareCacheEntry(
            "limited",
            ValueProducer(
                allocate=AbstractValue.Make(object()).Clone, calc=self._calc_limited
            ),
            prerequisites_of_calc=tickets,
        )
        self._actuation = self.DeclareVectorOutputPort(
            "actuation",
            n,
            lambda c, o: o.SetFromVector(self._limited.Eval(c)[0]),
            prerequisites_of_calc={self._limited.ticket()},
        )
        self._rate_limited = self.DeclareVectorOutputPort(
            "rate_limited",
            n,
            lambda c, o: o.SetFromVector(self._limited.Eval(c)[1].astype(float)),
            prerequisites_of_calc={self._limited.ticket()},
        )

    @property
    def max_step(self) -> np.ndarray:
        """[N m] the largest change per tick, per joint."""
        return self._step.copy()

    def get_input_port_torque_command(self):
        return self._command

    def get_input_port_applied_actuation(self):
        return self._applied

    def get_output_port_actuation(self):
        return self._actuation

    def get_output_port_rate_limited(self):
        return self._rate_limited

    def _calc_limited(self, context: Context, value) -> None:
        command = eval_finite(self._command, context)
        state = context.get_discrete_state(self._state).value()
        applied = last_applied(self._applied, context, state)
        if applied is None:
            value.set_value((command, np.zeros(len(command), dtype=bool)))
            return
        value.set_value(limit_rate(command, applied, self._step))

    def _update(self, context: Context, state: State) -> None:
        state.get_mutable_discrete_state(self._state).SetFromVector(
            after_tick(self._limited.Eval(context)[0])
        )
