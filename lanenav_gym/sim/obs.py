"""Layout of the vector observation (float32, 11 entries; ``obs="extended"``: 18).

``[A_x, A_y, B_x, B_y, C_x, C_y, v, omega, v_t, left_seen, right_seen]``: the target points A, B, C in the
robot frame (x forward, y left) [m], the measured speed v [m/s] and yaw rate omega [rad/s], the target
speed v_t [m/s] (the row's own v_t this episode when ``target_speed=(lo, hi)``), and whether the left /
right line of the ego lane was found (0/1).

``obs="extended"`` appends the state that the default observation hides, so that with actuation lags and
delays two different histories give different observations:

``[..., v_cmd, omega_cmd, v_ref, omega_ref, v_body, omega_body, target_age]``: the last command after
clipping (v [m/s], omega [rad/s]), the rate-limited command reference of the actuation model (v [m/s],
omega [rad/s]), the states of its speed and yaw body lags (v [m/s], omega [rad/s]; equal to the
reference when the profile has no body lag), and the age [s] of the targets A, B, C (time since the frame
or localisation pose they came from was captured: perception period plus latency).

Still hidden (documented limits of the Markov property): the commands in the command delay line other than
the last one (none in the built-in profiles: their command latency, 0 or 0.02 s, is below one control
period, so the last command is the only pending one), the targets captured but not yet released (under
``timing.perception_latency_s``), the GNSS/INS bias state and the generators' states.
"""

from __future__ import annotations

OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y = range(6)
OBS_V, OBS_OMEGA, OBS_VT, OBS_LEFT_SEEN, OBS_RIGHT_SEEN = range(6, 11)
OBS_SIZE = 11
OBS_NAMES = ("A_x", "A_y", "B_x", "B_y", "C_x", "C_y", "v", "omega", "v_t", "left_seen", "right_seen")

# obs="extended": the 11 entries above, then these
(OBS_V_CMD, OBS_OMEGA_CMD, OBS_V_REF, OBS_OMEGA_REF, OBS_V_BODY, OBS_OMEGA_BODY,
 OBS_TARGET_AGE) = range(11, 18)
OBS_EXT_SIZE = 18
OBS_EXT_NAMES = OBS_NAMES + ("v_cmd", "omega_cmd", "v_ref", "omega_ref", "v_body", "omega_body", "target_age")
