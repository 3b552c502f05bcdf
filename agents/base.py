"""Policy base class, observation layout and the SB3-compatible ``predict``.

Observation (float32, 11 entries; also accepted batched as ``(N, 11)``)::

    [A_x, A_y, B_x, B_y, C_x, C_y, v, omega, v_t, left_seen, right_seen]

A, B, C are the target points in the robot frame (x forward, y left) [m], nominally 2.0 / 2.5 / 3.0 m ahead;
v [m/s] and omega [rad/s] are the measured robot velocities, v_t the target speed [m/s], the flags 0/1.
The layout is the same as ``lanenav_gym.sim.obs`` (a test checks it).

Actions are ``(v [m/s], omega [rad/s])`` rows, float64, always inside the policy's :class:`Saturation`.
"""

from __future__ import annotations

import time
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lanenav_gym.errors import ConfigError, ControllerError, LanenavError, unknown_key_error

# the observation layout has one source: lanenav_gym.sim.obs (re-exported here for the policies)
from lanenav_gym.sim.obs import (  # noqa: F401
    OBS_A_X, OBS_A_Y, OBS_B_X, OBS_B_Y, OBS_C_X, OBS_C_Y, OBS_LEFT_SEEN, OBS_NAMES, OBS_OMEGA, OBS_RIGHT_SEEN,
    OBS_SIZE, OBS_V, OBS_VT,
)

ACT_SIZE = 2

#: Observation sanitisation: positions are clipped to +-POS_LIMIT [m], speeds to +-SPEED_LIMIT
#: (v_t to [0, SPEED_LIMIT]) before the laws are evaluated, so no finite input can overflow float64.
POS_LIMIT = 1.0e6
SPEED_LIMIT = 1.0e6


class UnknownParameterError(ConfigError, TypeError):
    """An unknown keyword (gain, saturation field or option); names it and the allowed ones."""


class WrongTypeError(ConfigError, TypeError):
    """An argument of the wrong type (a ConfigError, so a ValueError, and a TypeError)."""


def unknown_parameter(kind: str, bad: str, allowed: list[str] | tuple[str, ...]) -> UnknownParameterError:
    """The error for an unknown keyword ``bad`` (``lanenav_gym.errors.unknown_key_error``: the message and
    close-match rule of every unknown-key check)."""
    err = unknown_key_error(kind, bad, allowed, error=UnknownParameterError)
    assert isinstance(err, UnknownParameterError)
    return err


#: a lane-centred observation at 1.5 m/s, substituted for rows with NaN/inf before the control law runs
NOMINAL_OBS = np.array([2.0, 0.0, 2.5, 0.0, 3.0, 0.0, 1.5, 0.0, 1.5, 1.0, 1.0])




def raw_obs_batch(obs: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """``(obs as an (N, 11) float64 array, not sanitised, was_single)``; checks as :func:`as_obs_batch`."""
    if isinstance(obs, dict):
        raise TypeError("policies take the vector observation array, got a dict (use obs='vector')")
    if isinstance(obs, tuple) and len(obs) == 2 and not np.isscalar(obs[0]):
        raise TypeError(
            "got a 2-tuple: pass the observation only, not (obs, info) from env.reset(); "
            "e.g. obs, info = env.reset(); policy.predict(obs)"
        )
    try:
        a = np.asarray(obs, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"observation must be numbers of shape ({OBS_SIZE},) or (N, {OBS_SIZE}), got {obs!r}") from None
    if a.ndim == 1 and a.shape[0] == OBS_SIZE:
        return a[None, :], True
    if a.ndim == 2 and a.shape[1] == OBS_SIZE:
        return a, False
    raise ValueError(f"observation must have shape ({OBS_SIZE},) or (N, {OBS_SIZE}), got {a.shape}")


def _sanitise(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = a.copy()
    a[~np.isfinite(a)] = np.nan  # +-inf is as invalid as NaN: never clipped into a finite observation
    a[:, :6] = np.clip(a[:, :6], -POS_LIMIT, POS_LIMIT)
    a[:, OBS_V : OBS_OMEGA + 1] = np.clip(a[:, OBS_V : OBS_OMEGA + 1], -SPEED_LIMIT, SPEED_LIMIT)
    a[:, OBS_VT] = np.clip(a[:, OBS_VT], 0.0, SPEED_LIMIT)
    return a


def as_obs_batch(obs: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """Return ``(obs as a sanitised (N, 11) float64 array, was_single)``.

    Raises TypeError for an ``(obs, info)`` tuple or a dict, ValueError for a wrong shape.
    Non-finite entries (NaN, +-inf) become NaN (every policy returns NaN actions for that row).
    """
    a, single = raw_obs_batch(obs)
    return _sanitise(a), single


class Policy:
    """A deterministic controller mapping observations to ``(v, omega)`` (batched, numpy).

    Subclasses set ``name``, ``gains_cls``, ``TUNABLE`` and implement ``_control(obs, gains, sat)`` on an
    ``(N, 11)`` float64 batch, returning ``(v, omega)`` arrays of shape ``(N,)`` (clipped again here).

    Constructor keywords: ``gains`` (a ``gains_cls`` instance), any gain field (or alias such as
    ``k_ratio``), ``saturation`` (a :class:`Saturation`) or its fields ``v_min``, ``v_max_offset``,
    ``omega_max``, ``dt`` [s] (control period, only used by the as-printed ``omega_t``), ``schedule``
    (path to a JSON gain schedule or a :class:`Schedule`: gains interpolated in v_t per row) and
    ``blind_fallback`` (thesis 4.2: with no lane line seen, drive straight at v_min; default True).

    Built-in controllers evaluate through one compiled kernel (``agents.fastpath``, ``FAST_LAW``), the same
    for any N, per-row gains and schedules; ``compiled = False`` runs the numpy ``_control`` instead (the
    reference, bit-identical; a subclass overriding ``_control`` or ``_law`` always uses it).
    """

    name: ClassVar[str] = "policy"
    gains_cls: ClassVar[type]
    TUNABLE: ClassVar[Mapping[str, tuple[float, float, str]]] = {}
    #: extra constructor options of the subclass (documented there), for error messages
    OPTIONS: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        *,
        gains: Any = None,
        saturation: Any = None,
        dt: float = 0.02,
        schedule: Any = None,
        blind_fallback: bool = True,
        **kwargs: Any,
    ) -> None:
        from agents.saturation import Saturation
        from agents.schedule import Schedule

        gcls = self.gains_cls
        gain_names = set(gcls.field_names()) | set(gcls.ALIASES)
        sat_names = {f.name for f in fields(Saturation)}
        gain_kw = {k: v for k, v in kwargs.items() if k in gain_names}
        sat_kw = {k: v for k, v in kwargs.items() if k in sat_names}
        for k in kwargs:
            if k not in gain_names and k not in sat_names:
                allowed = sorted(gain_names | sat_names) + [
                    "gains", "saturation", "dt", "schedule", "blind_fallback", *self.OPTIONS
                ]
                raise unknown_parameter(f"parameter for controller {self.name!r}:", k, allowed)
        if gains is None:
            gains = gcls.from_kwargs(**gain_kw)
        else:
            if not isinstance(gains, gcls):
                raise ConfigError(
                    f"gains for {self.name!r} must be {gcls.__name__}, got {type(gains).__name__}"
                )
            if gain_kw:
                gains = gains.replace(**gain_kw)
        if saturation is None:
            saturation = Saturation(**sat_kw)
        else:
            if not isinstance(saturation, Saturation):
                raise ConfigError(f"saturation must be a Saturation, got {type(saturation).__name__}")
            if sat_kw:
                saturation = saturation.replace(**sat_kw)
        if isinstance(dt, (bool, np.bool_, str)):
            raise ConfigError(f"dt must be a number [s], got {dt!r}")
        try:
            dt_f = float(dt)
        except (TypeError, ValueError):
            raise ConfigError(f"dt must be a number [s], got {dt!r}") from None
        if not np.isfinite(dt_f) or not 0 < dt_f <= 1.0:
            raise ConfigError(f"dt must be a finite number in (0, 1] s, got {dt!r}")
        src = f" {schedule}" if isinstance(schedule, (str, Path)) else ""
        if schedule is not None and not isinstance(schedule, Schedule):
            if isinstance(schedule, (str, Path)):
                schedule = Schedule.load(schedule)
            elif isinstance(schedule, Mapping):
                schedule = Schedule.from_dict(schedule)
            else:
                raise ConfigError(
                    f"schedule must be a path, a dict or a Schedule, got {type(schedule).__name__}"
                )
        if schedule is not None:
            try:
                schedule.check_for(self.name, gain_names)
                # every table entry must be a valid gain (the gains class's own bounds), not only the
                # values at the speeds a run happens to use
                gains.replace(**{k: np.asarray(v) for k, v in schedule.gains.items()})
            except ConfigError as exc:
                raise ConfigError(f"gain schedule{src} (speeds {list(schedule.speeds)} m/s): {exc}") from None
        self._gains = gains
        self._saturation = saturation
        self._dt = dt_f
        self._schedule = schedule
        self._blind_fallback = bool(blind_fallback)
        self._setup_fast()

    # ------------------------------------------------------------------ properties
    @property
    def gains(self) -> Any:
        """The (frozen) gains; with a schedule, the base values the schedule overrides per row."""
        return self._gains

    @property
    def saturation(self) -> Any:
        """The shared :class:`~agents.saturation.Saturation` block."""
        return self._saturation

    @property
    def dt(self) -> float:
        """Control period [s] (used only by the as-printed ``omega_t = (phi_BC - phi_AB)/dt``)."""
        return self._dt

    @property
    def schedule(self) -> Any:
        """The gain schedule or None."""
        return self._schedule

    @classmethod
    def tunable(cls) -> dict[str, tuple[float, float, str]]:
        """Tunable parameters: ``name -> (low, high, "log" | "linear")`` (keywords accepted by make())."""
        return dict(cls.TUNABLE)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, gains={self._gains!r}, "
            f"saturation={self._saturation!r})"
        )

    # ------------------------------------------------------------------ evaluation
    def gains_for(self, v_t: NDArray[np.float64]) -> Any:
        """Gains used for a batch with target speeds ``v_t`` (N,): the fixed gains or the schedule's."""
        if self._schedule is None:
            return self._gains
        sched = self._schedule.evaluate(v_t)
        base = self._gains.as_dict()
        for alias, target in self.gains_cls.ALIASES.items():
            if alias in sched:
                base.pop(target, None)
        base.update(sched)
        return self.gains_cls.from_kwargs(**base)

    # ------------------------------------------------------------------ compiled path (agents.fastpath)
    #: law id of ``agents.fastpath`` (None: the numpy ``_control`` only)
    FAST_LAW: ClassVar[int | None] = None

    def _fast_law(self) -> int | None:
        return self.FAST_LAW

    def _fast_extra(self) -> tuple[float, ...]:
        """Parameters appended after the gains (subclass options such as the MPC horizon)."""
        return ()

    def _setup_fast(self) -> None:
        self._law_id = self._fast_law()
        owner = next((c for c in type(self).__mro__ if "FAST_LAW" in c.__dict__), None)
        if owner is not None and any(getattr(type(self), m, None) is not getattr(owner, m, None)
                                     for m in ("_control", "_law")):
            self._law_id = None  # a subclass changed the law: the compiled one would not be it
        #: evaluate with the compiled kernel (bit-identical to the numpy laws; False: the numpy ``_control``)
        self.compiled = self._law_id is not None
        self._fast_prm = None
        sizes = {n for n in (self._gains.batch_size, self._saturation.batch_size) if n is not None}
        if self._law_id is not None and self._schedule is None and len(sizes) <= 1:
            self._fast_prm = self._param_rows(self._gains, sizes.pop() if sizes else 1)

    def _param_rows(self, g: Any, n: int) -> NDArray[np.float64]:
        """(1, P) or (n, P) parameter rows of ``agents.fastpath.act_rows`` for gains ``g``."""
        sat = self._saturation
        cols = [sat.v_min, sat.v_max_offset, sat.omega_max, float(self._blind_fallback), self._dt]
        cols += [getattr(g, f.name) for f in fields(g)]
        cols += list(self._fast_extra())
        if not any(isinstance(c, np.ndarray) for c in cols):
            return np.array([cols], dtype=np.float64)
        cols = [np.broadcast_to(np.asarray(c, np.float64), (n,)) for c in cols]
        return np.ascontiguousarray(np.stack(cols, 1))

    def _check_batch(self, g: Any, n: int) -> None:
        for what, bs in (("gains", g.batch_size), ("saturation", self._saturation.batch_size)):
            if bs is not None and bs != n:
                raise ValueError(f"{what} arrays have batch size {bs} but the observation batch is {n}")

    def _call_params(self, prm: NDArray[np.float64], n: int) -> NDArray[np.float64]:
        """The parameter rows of this call (a policy with per-row state, ``mpc``, appends it); default ``prm``."""
        return prm

    def bind(self, config: Any) -> None:
        """Called by the episode loop (``lanenav_gym.sim.rollout.drive_episodes``) with the ``SimConfig`` of
        the simulation the policy is about to drive, before its first step. Built-in controllers ignore it,
        except ``mpc``, whose robot model takes the timing and the yaw-rate lag from it (``agents.convex``)."""
        return None

    def _fast_done(self, n: int, fails: int, seconds: float) -> None:
        """Hook after a compiled evaluation of ``n`` rows (solver statistics)."""

    def act(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Actions ``(v [m/s], omega [rad/s])`` for ``obs`` (11,) -> (2,) or (N, 11) -> (N, 2)."""
        a, single = raw_obs_batch(obs)
        n = a.shape[0]
        law = self._law_id
        if law is not None and self.compiled:
            from agents import fastpath

            kernel = fastpath.qp_rows if law >= fastpath.LAW_CLF_QP else fastpath.act_rows
            prm = self._fast_prm
            if prm is not None and prm.shape[0] not in (1, n):
                self._check_batch(self._gains, n)  # raises: gain arrays of another batch size
            if prm is None:  # a schedule: one parameter row per observation row
                v_t = np.clip(a[:, OBS_VT], 0.0, SPEED_LIMIT)
                v_t[~np.isfinite(a).all(axis=1)] = NOMINAL_OBS[OBS_VT]  # as the numpy path (a NaN row)
                g = self.gains_for(v_t)
                self._check_batch(g, n)
                prm = self._param_rows(g, n)
            prm = self._call_params(prm, n)
            out = np.empty((n, ACT_SIZE), dtype=np.float64)
            t0 = time.perf_counter()
            fails = kernel(np.ascontiguousarray(a), prm, law, out)
            self._fast_done(n, fails, time.perf_counter() - t0)
            return out[0] if single else out
        o = _sanitise(a)
        bad = np.isnan(o).any(axis=1)
        if bad.any():
            # NaN in, NaN out: the control law runs on a nominal observation for those rows (solvers
            # reject NaN parameters, and a clip or a max() could turn NaN into a finite action)
            o[bad] = NOMINAL_OBS
        v_t = o[:, OBS_VT]
        g = self.gains_for(v_t)
        self._check_batch(g, n)
        sat = self._saturation
        if self._user_law:
            v, w = self._user_control(o, g, sat, bad)
        else:
            v, w = self._control(o, g, sat)
        v, w = sat.apply(np.asarray(v, dtype=np.float64), np.asarray(w, dtype=np.float64), v_t)
        if self._blind_fallback:
            blind = (o[:, OBS_LEFT_SEEN] < 0.5) & (o[:, OBS_RIGHT_SEEN] < 0.5)
            if np.any(blind):
                v_lo, _ = sat.v_bounds(v_t)
                v = np.where(blind, v_lo, v)
                w = np.where(blind, 0.0, w)
        out = np.empty((n, ACT_SIZE), dtype=np.float64)
        out[:, 0] = v
        out[:, 1] = w
        out[bad] = np.nan
        return out[0] if single else out

    __call__ = act

    def _control(self, obs: NDArray[np.float64], gains: Any, sat: Any) -> tuple[NDArray, NDArray]:
        raise NotImplementedError

    #: True for a controller defined outside the project (a plugin): its law is checked per call (set once per
    #: class by ``__init_subclass__``, not per ``act``)
    _user_law: bool = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._user_law = not cls.__module__.startswith(("agents.", "lanenav_gym.", "tuning."))

    def _user_control(self, o: NDArray[np.float64], g: Any, sat: Any,
                      bad: NDArray[np.bool_]) -> tuple[NDArray, NDArray]:
        """``_control`` of a user's controller: an exception, a wrong shape or a non-finite action for a
        finite observation becomes one ControllerError naming the controller (and the line that raised)."""
        import traceback

        n = o.shape[0]
        try:
            v, w = self._control(o, g, sat)
            v, w = np.asarray(v, dtype=np.float64), np.asarray(w, dtype=np.float64)
        except LanenavError:
            raise
        except Exception as exc:
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            raise ControllerError(f"controller {self.name!r} ({type(self).__module__}) raised "
                                  f"{type(exc).__name__}: {exc} (at {frame.filename}:{frame.lineno})") from exc
        for what, x in (("v", v), ("omega", w)):
            if x.shape not in ((), (n,)):
                raise ControllerError(f"controller {self.name!r} returned {what} of shape {x.shape} for {n} "
                                      f"observation rows; expected shape ({n},)")
            rows = ~np.isfinite(np.broadcast_to(x, (n,))) & ~bad
            if rows.any():
                i = int(np.flatnonzero(rows)[0])
                raise ControllerError(f"controller {self.name!r} returned {what} = "
                                      f"{float(np.broadcast_to(x, (n,))[i])} for the finite observation of row "
                                      f"{i}; (v [m/s], omega [rad/s]) must be finite numbers")
        return v, w

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Reset internal state of the rows in ``mask`` (all rows if None). Built-in controllers are
        stateless, so this is a no-op unless a subclass documents state."""
        return None

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float64], Any]:
        """SB3 ``PolicyPredictor.predict``: ``(actions, state)``, same rank as ``observation``.

        ``episode_start`` (N,) bool resets those rows first; ``state`` is passed through (None);
        ``deterministic`` is accepted for compatibility (controllers are deterministic).
        """
        if isinstance(observation, tuple) and len(observation) == 2:
            raise TypeError(
                "predict() got a 2-tuple: pass the observation only, not (obs, info) from env.reset(); "
                "e.g. obs, info = env.reset(); action, _ = policy.predict(obs)"
            )
        if episode_start is not None:
            mask = np.atleast_1d(np.asarray(episode_start, dtype=bool))
            if mask.any():
                self.reset(mask)
        return self.act(observation), state
