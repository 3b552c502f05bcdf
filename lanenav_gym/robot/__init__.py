"""Differential-drive robot (Honda AI Formula): parameters and the compiled dynamics (``drive_row``)."""

from lanenav_gym.robot.drive import DiffDriveParams, DriveState

__all__ = ["DiffDriveParams", "DriveState"]
