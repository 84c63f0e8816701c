"""Names of the state and input vector entries, so no other module uses magic indices.

Plant state x (12): body velocities and rates nu = [u v w p q r] (m/s, rad/s, body FRD), Euler angles
eta2 = [phi theta psi] (rad, ZYX), position eta1 = [x y z] (m, NED; z is depth).
Inputs U (3): [delta_s, delta_r, X_prop] = stern plane (rad), rudder (rad), propeller thrust (N).
This is the paper's eq. (16) order; its eq. (10) prints [delta_r, delta_s, X_prop] and is not used.

Sign convention (Prestero's): positive stern plane = trailing edge down, pitches the nose DOWN (q < 0);
positive rudder = trailing edge to port... i.e. a positive rudder makes the vehicle turn to PORT (r < 0).
"""

from __future__ import annotations

from typing import Final

U, V, W, P, Q, R = 0, 1, 2, 3, 4, 5
PHI, THETA, PSI = 6, 7, 8
X, Y, Z = 9, 10, 11
NX: Final = 12
NX_LPV: Final = 9  # the quasi-LPV model drops the position (it does not feed back into the dynamics)

STERN, RUDDER, THRUST = 0, 1, 2
NU_IN: Final = 3

STATE_NAMES: Final = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z")
INPUT_NAMES: Final = ("stern_rad", "rudder_rad", "thrust_n")
TRACKED: Final = (U, Q, R)  # the controlled outputs: forward speed, pitch rate, yaw rate (paper eq. 33)
TRACKED_NAMES: Final = ("u", "q", "r")
