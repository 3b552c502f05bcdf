"""Layout of the vector observation (float32, 11 entries).

``[A_x, A_y, B_x, B_y, C_x, C_y, v, omega, v_t, left_seen, right_seen]``: the target points A, B, C in the
robot frame (x forward, y left) [m], the measured speed v [m/s] and yaw rate omega [rad/s], the target
speed v_t [m/s], and whether the left / right line of the ego lane was found (0/1).
"""

from __future__ import annotations

OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y = range(6)
OBS_V, OBS_OMEGA, OBS_VT, OBS_LEFT_SEEN, OBS_RIGHT_SEEN = range(6, 11)
OBS_SIZE = 11
OBS_NAMES = ("A_x", "A_y", "B_x", "B_y", "C_x", "C_y", "v", "omega", "v_t", "left_seen", "right_seen")
