"""Many plants stepped in one call (pure): the batch of :mod:`trisitl.batch` and of campaigns.

A :class:`PlantBatch` stacks the vectors of N :class:`~sitl_plant.dynamics.Plant` (each its own
airframe, options and state) into two matrices, one row a vehicle, and steps them all with
:func:`plant_step_batch`: a loop, inside the compiled code, over the same kernel
:func:`~sitl_plant.dynamics.plant_step` that one plant's ``step`` calls. The plants stay views of
their rows (their state, outputs and actuators read the batch). A plant with a wind field
(turbulence, gusts) or a battery has its wind and speed scale moved in Python around the step, as
its own ``step`` does.
"""

from __future__ import annotations

from collections.abc import Sequence

from trisitl_foundation.compiled import kernel, matrix

from sitl_plant.dynamics import Plant, plant_step
from sitl_plant.layout import PARAM_SIZE, STATE_SIZE


@kernel
def plant_step_batch(S, P, C):
    """One step of every plant: row ``i`` of ``S``, ``P`` toward the command row ``C[i]`` (rotor
    speeds 1-3 in rpm, tail angle in rad)."""
    for i in range(len(S)):
        c = C[i]
        plant_step(S[i], P[i], c[0], c[1], c[2], c[3])


class PlantBatch:
    """N plants stepped together. ``commands`` of :meth:`step`: N rows of (w1, w2, w3, alpha)."""

    def __init__(self, plants: Sequence[Plant]):
        self.plants = list(plants)
        n = len(self.plants)
        self.S = matrix(n, STATE_SIZE)
        self.P = matrix(n, PARAM_SIZE)
        self.C = matrix(n, 4)
        for i, p in enumerate(self.plants):
            p.bind(self.S[i], self.P[i])
        self._python = [i for i, p in enumerate(self.plants) if p._wind_field is not None or p.battery is not None]

    def __len__(self) -> int:
        return len(self.plants)

    def step(self, commands=None) -> None:
        """Advance every plant one step toward ``commands`` (default: the rows of ``self.C``)."""
        C = self.C if commands is None else commands
        for p in self.plants:
            if p.cfg.__dict__.get("_version", 0) != p._options:
                p.reread_options()
        for i in self._python:  # this step's wind, as Plant.step moves it
            if self.plants[i]._wind_field is not None:
                self.plants[i].move_wind()
        plant_step_batch(self.S, self.P, C)
        for i in self._python:
            if self.plants[i].battery is not None:
                self.plants[i].drain_battery()
