"""Timing and sensor parameters of the simulation core (frozen, validated; defaults = the ``ideal`` profile).

Timing model (one env ``step()`` = one control period ``SimConfig.dt``, split into physics substeps of
``DiffDriveParams.physics_dt_s``; every delay and period below is rounded to whole substeps):

- The policy is called once per control period; its command is held for the period and reaches the
  wheels through a per-row delay line of ``command_latency_s`` (plus ``robot.latency_steps`` control
  periods, the older way of saying the same thing).
- Frames (vision mode) or localisation poses (preset mode) are captured every ``perception_period_s``
  (None or 0: once per control period, at its end, which is the ideal behaviour) on substep boundaries;
  capture times count from the reset. Each capture's targets are released to the controller
  ``perception_latency_s`` after the capture; the observation after a step holds the newest result
  released by the end of the period. Until the first release after a reset it holds the reset
  observation (ground truth perceived at the start pose). Camera images (``obs="image"``, videos) are
  the newest captured frame, without the perception latency (only the targets are delayed).

Sensor model: the GNSS/INS estimate of the pose is a per-row state in both modes (true pose + an
Ornstein-Uhlenbeck position offset stepped once per control period, optionally seen through a first-order
filter (``gnss_bias_smoothing_s``: a smooth, second-order offset) and started at a fraction of a stationary
draw (``gnss_bias_initial_fraction``) + a constant heading bias, plus white
position and heading noise per sample; ``lanenav_gym.sim.core._estimate``). The measured lateral and
heading errors (``StepInfo.e_y_meas`` / ``e_psi_meas``, the thesis-compared lap metrics) are of that
estimate in both modes; preset mode also perceives from it (each capture: the current offset and bias,
with its own white noise); vision mode renders the camera at the true
capture pose with a misaligned camera (yaw/pitch offsets, the pipeline back-projects with the nominal
one), drops frames with a probability and adds Gaussian noise to the targets; the measured yaw rate
in the observation carries gyro noise (drawn once per control period) in both modes. All noise comes from
a per-row generator in the compiled core seeded from the row's numpy generator at reset (only when a
noise source of the row is on, so the ideal profile draws nothing extra); the estimate's offset and the
noise of the measured pose come from a second per-row stream, seeded from a child of the row's seed
sequence (spawning draws nothing from the row's generator): in vision mode the trajectory does not depend
on the GNSS/INS parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

from lanenav_gym.spec import param, validate


@dataclass(frozen=True, kw_only=True)
class TimingParams:
    """Perception and command timing [s] (the control period is ``SimConfig.dt``).

    Attributes:
        perception_period_s: time between captures [s]; None or 0 = once per control period (at its end).
        perception_latency_s: capture to targets-at-the-controller delay [s].
        command_latency_s: policy output to wheel-command delay [s] (added to ``robot.latency_steps``).
    """

    perception_period_s: float | None = param(0.0, kind="float", lo=0.0, hi=10.0, optional=True, unit="s",
                                              doc="time between captures (0 or None: every control period)")
    perception_latency_s: float = param(0.0, lo=0.0, hi=5.0, unit="s",
                                        doc="capture to targets-at-the-controller delay")
    command_latency_s: float = param(0.0, lo=0.0, hi=5.0, unit="s", doc="policy output to wheel command delay")

    def __post_init__(self) -> None:
        validate(self)
        if self.perception_period_s is None:
            object.__setattr__(self, "perception_period_s", 0.0)


@dataclass(frozen=True, kw_only=True)
class SensorParams:
    """Sensor errors (all 0 = ideal sensors).

    Attributes:
        gyro_noise_std_radps: white noise on the measured yaw rate of the observation [rad/s].
        gnss_noise_std_m: white noise per axis on the GNSS/INS position, per preset capture and per
            measured-pose sample [m].
        gnss_bias_std_m: stationary std per axis of the slowly wandering GNSS/INS position offset [m]
            (both modes: preset targets and the measured errors; it cancels in preset mode's measured error).
        gnss_bias_time_constant_s: correlation time of that offset (Ornstein-Uhlenbeck) [s].
        gnss_bias_smoothing_s: when > 0 the offset is the Ornstein-Uhlenbeck state passed through a
            first-order filter of this time constant [s] (a second-order Gauss-Markov process: smooth, its
            increments over dt scale with dt rather than sqrt(dt)); the driving noise is scaled so that the
            offset keeps the stationary std ``gnss_bias_std_m`` exactly (discrete time). 0: the plain offset.
        gnss_bias_initial_fraction: the offset (and its driving state) at reset is this fraction of a draw
            from the stationary law (1: stationary; 0: the estimate starts exact and wanders off).
        heading_noise_std_rad: white noise on the GNSS/INS heading, per capture and per sample [rad].
        heading_bias_rad: constant heading (IMU yaw) bias of the GNSS/INS [rad] (preset targets and the
            measured heading error).
        camera_yaw_offset_rad: vision mode: camera yaw misalignment (positive looks left) [rad].
        camera_pitch_offset_rad: vision mode: camera pitch misalignment (positive looks down) [rad].
        target_noise_std_m: vision mode: white noise on each target coordinate, per frame [m].
        frame_drop_prob: vision mode: probability that a captured frame yields no result.
        camera_lateral_offset_m: vision mode: lateral mounting offset of the camera (positive left) [m]
            that the pipeline does not know: frames are rendered from a camera this far left of the robot's
            centre line and back-projected as if it were centred (the perceived lane shifts by -offset).
        lane_track_gate_m: vision mode: lane tracking across frames
            (``lanenav_gym.perception.pipeline.LaneTracker``): a frame's centre line must lie within this
            distance [m] of the one predicted from the previous frame, and a single line is read as the
            left or the right one by which reading is nearer the prediction (0: off, frames on their own).
        target_smoothing: vision mode: factor a of an exponential filter on the targets across frames,
            new = (1 - a) * frame + a * previous (previous moved into the new frame) (0: off).
    """

    gyro_noise_std_radps: float = param(0.0, lo=0.0, hi=1.0, unit="rad/s", doc="gyro white noise")
    gnss_noise_std_m: float = param(0.0, lo=0.0, hi=2.0, unit="m", doc="GNSS/INS white position noise")
    gnss_bias_std_m: float = param(0.0, lo=0.0, hi=5.0, unit="m", doc="GNSS/INS wandering offset std")
    gnss_bias_time_constant_s: float = param(30.0, lo=0.1, hi=1e4, unit="s",
                                             doc="GNSS/INS offset correlation time")
    gnss_bias_smoothing_s: float = param(0.0, lo=0.0, hi=1e3, unit="s",
                                         doc="time constant of the first-order filter the GNSS/INS offset is "
                                             "seen through (second-order Gauss-Markov; same stationary std; "
                                             "0: the plain Ornstein-Uhlenbeck offset)")
    gnss_bias_initial_fraction: float = param(1.0, lo=0.0, hi=1.0, unit="-",
                                              doc="the offset at reset is this fraction of a stationary draw "
                                                  "(1: stationary; 0: starts at 0, as a GNSS/INS aligned at the "
                                                  "start)")
    heading_noise_std_rad: float = param(0.0, lo=0.0, hi=0.5, unit="rad", doc="INS heading white noise")
    heading_bias_rad: float = param(0.0, lo=-0.5, hi=0.5, unit="rad", doc="INS heading bias")
    camera_yaw_offset_rad: float = param(0.0, lo=-0.3, hi=0.3, unit="rad", doc="camera yaw misalignment")
    camera_pitch_offset_rad: float = param(0.0, lo=-0.3, hi=0.3, unit="rad", doc="camera pitch misalignment")
    target_noise_std_m: float = param(0.0, lo=0.0, hi=2.0, unit="m", doc="vision target white noise")
    frame_drop_prob: float = param(0.0, lo=0.0, hi=0.95, unit="-", doc="probability of a dropped frame")
    camera_lateral_offset_m: float = param(0.0, lo=-0.3, hi=0.3, unit="m",
                                           doc="camera mounted this far left of the robot's centre line, "
                                               "unknown to the pipeline (it back-projects from a centred camera)")
    lane_track_gate_m: float = param(0.0, lo=0.0, hi=5.0, unit="m",
                                     doc="lane tracking: reject a frame's centre line farther than this from "
                                         "the one predicted from the previous frame (0: every frame on its own)")
    target_smoothing: float = param(0.0, lo=0.0, hi=0.95, unit="-",
                                    doc="exponential smoothing factor of the vision targets across frames "
                                        "(0: none)")

    def __post_init__(self) -> None:
        validate(self)
