"""The simulated vehicle: one plant step = actuator model then rigid-body RK4, used by every simulator.

The in-process runner, the campaigns and the SITL vehicle all advance their vehicle with :meth:`Plant.step`, so
they fly the same vehicle: commands go through the actuator model (``autopilot.model.actuators``) and the
actual positions it returns are held over the step while the compiled RK4 (``autopilot.model.plant_jit``)
integrates the dynamics with the ocean current.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from autopilot.model.actuators import ActuatorModel, trim_position
from autopilot.model.plant_jit import JitPlant
from autopilot.model.state import U
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]


class PlantState(NamedTuple):
    """The simulated vehicle at one instant."""

    x: Array
    """Rigid-body state (12,) (``autopilot.model.state``)."""
    actuators: Array
    """Actual actuator positions (3,): [stern rad, rudder rad, thrust N]."""


class Plant:
    """One vehicle file flown in an ocean current. ``step`` takes explicit state in and returns the new state."""

    def __init__(self, vehicle: Vehicle, current_ned: Array | None = None) -> None:
        self.vehicle = vehicle
        self.actuators = ActuatorModel.of(vehicle)
        self.body = JitPlant(vehicle)
        cur = None if current_ned is None else np.asarray(current_ned, dtype=np.float64)
        self.current_ned = cur if cur is not None and np.any(cur != 0.0) else None
        """Ocean current (3,) m/s NED, or None for still water."""

    def initial(self, x0: Array) -> PlantState:
        """The state at the start of a run: x0, fins centred and the thrust at trim for x0's forward speed."""
        x = np.array(x0, dtype=np.float64)
        return PlantState(x, trim_position(self.vehicle, float(x[U])))

    def step(
        self, state: PlantState, command: Array, dt_s: float, stuck_fin: tuple[int, float] | None = None
    ) -> PlantState:
        """The state dt_s later, the actuators driven by ``command`` [stern rad, rudder rad, thrust N].

        ``stuck_fin``: (index, angle rad) of a fin jammed at that angle whatever is commanded (fault injection).
        The returned ``actuators`` are the positions that were held over the step.
        """
        applied = self.actuators.step(state.actuators, command, dt_s)
        if stuck_fin is not None:
            applied[stuck_fin[0]] = stuck_fin[1]
        return PlantState(self.body.rk4_step(state.x, applied, dt_s, self.current_ned), applied)
