"""The vehicle model: description, state layout, 6-DOF dynamics, compiled plant, quasi-LPV form."""
