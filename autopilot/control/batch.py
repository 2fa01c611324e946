"""Many controllers stepped in one call (pure): the batch of :mod:`trisitl.batch` and of campaigns.

A :class:`ControllerBatch` stacks the vectors of N
:class:`~autopilot.control.controller.GeometricController` (each its own airframe belief, gains,
resolver and envelope) into three matrices, one row a vehicle, and steps them all with
:func:`control_step_batch`: a loop, inside the compiled code, over the same kernel
:func:`~autopilot.control.controller.control_step` that one controller's ``update`` calls. The
controllers stay views of their rows.

The inputs of a step are one row a vehicle of :data:`INPUT_SIZE` floats (:func:`input_row`): the
state estimate, the reference sample, the step and the landing flag.
"""

from __future__ import annotations

from collections.abc import Sequence

from trisitl_foundation.compiled import as_floats, kernel, matrix

from autopilot.control.controller import ControlOutput, GeometricController, control_step, output_from
from autopilot.control.layout import OUTPUT_SIZE, PARAM_SIZE, STATE_SIZE

# one row of inputs: position 0-2, velocity 3-5, R 6-14 (row-major), angular velocity 15-17,
# reference position 18-20, velocity 21-23, acceleration 24-26, yaw 27, dt 28, landing 29 (1.0 or 0.0)
INPUT_SIZE = 30


@kernel
def control_step_batch(S, P, O, I):  # noqa: E741  # the matrices' names of autopilot/control/layout.py
    """One control step of every controller: row ``i`` of ``S``, ``P``, the inputs ``I[i]``, the
    outputs into ``O[i]``."""
    for i in range(len(S)):
        u = I[i]
        control_step(
            S[i],
            P[i],
            O[i],
            (u[0], u[1], u[2]),
            (u[3], u[4], u[5]),
            ((u[6], u[7], u[8]), (u[9], u[10], u[11]), (u[12], u[13], u[14])),
            (u[15], u[16], u[17]),
            (u[18], u[19], u[20]),
            (u[21], u[22], u[23]),
            (u[24], u[25], u[26]),
            u[27],
            u[28],
            u[29] != 0.0,
        )


def input_row(row, state, ref, dt: float, landing: bool = False) -> None:
    """Write one vehicle's inputs (a VehicleState, a ReferenceSample) into ``row``."""
    values = (
        *state.position,
        *state.velocity,
        *state.R[0],
        *state.R[1],
        *state.R[2],
        *state.angular_velocity,
        *ref.position,
        *ref.velocity,
        *ref.acceleration,
        ref.yaw,
        dt,
        1.0 if landing else 0.0,
    )
    for k, x in enumerate(values):
        row[k] = x


class ControllerBatch:
    """N controllers stepped together."""

    def __init__(self, controllers: Sequence[GeometricController]):
        self.controllers = list(controllers)
        n = len(self.controllers)
        self.S = matrix(n, STATE_SIZE)
        self.P = matrix(n, PARAM_SIZE)
        self.O = matrix(n, OUTPUT_SIZE)
        self.I = matrix(n, INPUT_SIZE)
        for i, c in enumerate(self.controllers):
            c.bind(self.S[i], self.P[i], self.O[i])

    def __len__(self) -> int:
        return len(self.controllers)

    def step(self, inputs=None) -> None:
        """One control step of every controller on ``inputs`` (default: the rows of ``self.I``)."""
        control_step_batch(self.S, self.P, self.O, self.I if inputs is None else inputs)

    def output(self, i: int) -> ControlOutput:
        """Vehicle ``i``'s ControlOutput of the last step."""
        return output_from(as_floats(self.O[i]))
