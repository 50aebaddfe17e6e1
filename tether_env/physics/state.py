"""State and input layout, and the sign conventions, defined once for the whole project.

Frame: the probe's LVLH frame, origin at the planet centre, rotating at ``phidot``::

          x (radial, up)
          ^          orbiter
          |         o
          |       /  b1 = (cos theta_t, sin theta_t): tether, from the attachment point to the orbiter
          |     /    theta_t > 0: the orbiter is ahead of the probe (the tether trails the probe back)
          |   / theta_t
          | /
    nose <=(*)=--- c.p.      probe: nose (sphere, c.m. "*") ahead, plate behind; the plate lies in the
          |                  c.m.-c.p. line. e_cp = (sin theta_p, -cos theta_p) points from the c.m. to the
          +---------------> y (along-track, direction of flight)
                             c.p.; theta_p > 0 lifts the tail: nose down, negative angle of attack,
                             negative lift. z = x cross y is the orbit normal; both angles are positive
                             about +z, and so are phi and phidot (prograde orbit).

The attachment point sits on the c.m.-c.p. line at ``lambda * r_cp * e_cp`` from the c.m. (paper Eq. 7):
``lambda > 0`` between the c.m. and the c.p., ``lambda < 0`` ahead of the c.m.

State (paper Eq. 13, with the longitude ``phi`` appended; the linear analysis drops ``phi``):

| index         | symbol        | meaning                                          | unit  |
|---------------|---------------|--------------------------------------------------|-------|
| R             | R_p           | distance of the probe c.m. from the planet centre | m     |
| THETA_T       | theta_t       | tether angle from the probe's local vertical     | rad   |
| THETA_P       | theta_p       | probe attitude in LVLH (0: plate horizontal)     | rad   |
| R_DOT         | Rdot_p        | radial velocity                                  | m/s   |
| PHI_DOT       | phidot        | orbital rate of the probe                        | rad/s |
| THETA_T_DOT   | thetadot_t    | tether rate relative to LVLH                     | rad/s |
| THETA_P_DOT   | thetadot_p    | probe rate relative to LVLH                      | rad/s |
| PHI           | phi           | inertial longitude of the probe                  | rad   |

Inputs ``u = [lambda, T_x, T_y]``: attachment point (-), thrust at the orbiter along the probe's LVLH x
(radial) and y (along-track), N.
"""

from __future__ import annotations

R, THETA_T, THETA_P, R_DOT, PHI_DOT, THETA_T_DOT, THETA_P_DOT, PHI = range(8)
N_STATE = 8
N_LINEAR_STATE = 7  # the state of Eq. 13, without phi
STATE_NAMES = ("R_p", "theta_t", "theta_p", "Rdot_p", "phidot", "thetadot_t", "thetadot_p", "phi")
STATE_UNITS = ("m", "rad", "rad", "m/s", "rad/s", "rad/s", "rad/s", "rad")

LAMBDA, THRUST_X, THRUST_Y = range(3)
N_INPUT = 3
INPUT_NAMES = ("lambda", "T_x", "T_y")
INPUT_UNITS = ("-", "N", "N")
