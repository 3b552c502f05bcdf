"""An example user controller for lanenav, defined outside the package: a PD lateral controller.

Load it with ``--plugin`` on any command that builds policies (the workers of ``--workers N`` and of a dask
``--scheduler`` import it too)::

    lanenav evaluate --plugin examples/my_controllers.py --controller pd-lat --speed 1.5
    lanenav tune --plugin examples/my_controllers.py --controller pd-lat --speeds 1.5 2.5 --budget 300

or from Python: ``agents.load_plugins(["examples/my_controllers.py"]); agents.make("pd-lat")``.

Law (robot frame, x forward, y left; e_y [m] lateral error, left > 0; e_psi [rad] heading error; kappa
[1/m] path curvature, all estimated from the target points A, B, C by ``agents.geometry.path_estimate``)::

    v     = clip(v_t)                                           [m/s]
    omega = clip(v kappa  -  k_p e_y  -  k_d v sin(e_psi))      [rad/s]

``v sin(e_psi)`` is d(e_y)/dt, so ``k_p`` [1/(m s)] is the proportional and ``k_d`` [1/m] the derivative
gain on the lateral error; ``ff`` [-] scales the curvature feed-forward ``v kappa``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

import agents
from agents.base import OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y, OBS_VT, Policy
from agents.gains import Gains
from agents.geometry import path_estimate


@dataclass(frozen=True, eq=False)
class PDLatGains(Gains):
    """PD lateral gains: k_p [1/(m s)] on e_y, k_d [1/m] on d(e_y)/dt = v sin(e_psi), ff [-] feed-forward.

    Validated on construction (finite, >= 0; ``ff`` in [0, 2]); fields may be (N,) arrays (one gain set
    per batch row), which is how ``lanenav tune`` evaluates a population in one batch.
    """

    k_p: float | NDArray[np.float64] = 0.5
    k_d: float | NDArray[np.float64] = 1.0
    ff: float | NDArray[np.float64] = 1.0

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"ff": (0.0, 2.0)}


class PDLatPolicy(Policy):
    """``pd-lat``: PD on the lateral error plus curvature feed-forward; speed = target speed."""

    name: ClassVar[str] = "pd-lat"
    gains_cls: ClassVar[type] = PDLatGains
    #: what ``lanenav tune`` searches: name -> (low, high, "log" | "linear")
    TUNABLE = {"k_p": (0.1, 20.0, "log"), "k_d": (0.05, 10.0, "log"), "ff": (0.0, 1.5, "linear")}

    def _control(self, obs: NDArray[np.float64], gains: PDLatGains, sat) -> tuple[NDArray, NDArray]:
        est = path_estimate(*(obs[:, i] for i in (OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y)))
        v_t = obs[:, OBS_VT]
        v = sat.clip_v(v_t, v_t)
        omega = gains.ff * v * est.kappa - gains.k_p * est.e_y - gains.k_d * v * np.sin(est.e_psi)
        return v, sat.clip_omega(omega)


agents.register("pd-lat", PDLatPolicy, overwrite=True)
