"""Differential-drive robot (Honda AI Formula): parameters and batched dynamics."""

from lanenav_gym.robot.drive import DiffDriveParams, DriveState, LimitHits, body_velocity, drive_step, wheel_speeds

__all__ = ["DiffDriveParams", "DriveState", "LimitHits", "body_velocity", "drive_step", "wheel_speeds"]
