"""The tuning objective (lower is better) and the scenarios it is evaluated on.

Cost of one evaluation (one gain set driving one episode of one scenario), from its lap metrics
(``lanenav_gym.metrics``) and the distance it covered::

    J =  w_lateral      * LAT / s_lateral                        (LAT = mean, RMS or max |e_y|: ``lateral_stat``)
       + w_heading      * mae_heading_true_rad / s_heading       (mean |e_psi|)

(both of the *true* pose: ``mae_lateral_true_m``, ``rms_lateral_m``, ``max_abs_lateral_m``, gains should
track the road, not a GNSS/INS offset; the thesis tables compare the measured ``mae_lateral_m``, see
``lanenav_gym.metrics.lap``)
       + w_speed        * |speed_deviation_pct| / 10 %           (v_t - mean v, relative)
       + w_accum        * accumulated_heading_rad / (2 pi rad per 100 m) * (100 m / distance)
       + w_time         * (t_done - D / v_t) / (D / v_t)         (time over the ideal, relative)
       + w_departure    * lane_departures                        (times the centre left the lane)
       + w_unfinished   * (1 + remaining fraction of D)          (episode ended before D: off road / timeout)
       + w_omega        * mean_abs_yaw_rate_radps / s_omega      (control effort: mean |omega|; w = 0 by default)
       + w_effort       * mean_abs_delta_omega_radps / s_effort  (control effort: mean |delta omega| per step)

Scales (``Objective.scales``): ``fixed`` = ``FIXED_SCALES`` (s_lateral 0.1 m, s_heading 0.05 rad, s_omega
0.2 rad/s, s_effort 0.01 rad/s per step: the original objective, in every mode); ``baseline`` = the
controller's default gains' own mean statistics at each speed, measured on the first generation's
scenarios (``baseline_scales``): the defaults then score ~w per term, whatever the controller, profile or
mode (measured MAE |e_y| of the defaults over a preset lap: 1-4 mm for stanley / pure pursuit on the
``ideal`` profile, 0.24-1.6 m for thesis / stanley / pure pursuit on ``field``, so no fixed scale fits).

A user cost function (``Objective.cost = "MODULE:FUNCTION"``) replaces J by ``f(metrics, scenario)``. Hard
constraints (``Objective.require``, e.g. ``lap_completed>=1``, ``max_abs_lateral_m<=0.5``) are checked on
every episode: a violating episode costs ``INFEASIBLE_COST`` (1e6) + J, a candidate with one costs at least
1e6, and the final choice of ``tuning.runner`` never picks a candidate with a violation in its
re-evaluation (if every candidate violates one, the defaults are kept and the stage is marked
``feasible: false``).

D is the episode distance (``Scenarios.lap_fraction`` of a lap, or ``laps`` laps); an unfinished row uses
the time of its end for ``t_done``. The candidate's cost is the mean of J over its scenarios. The defaults
put the weight on lateral tracking (the target of the thesis's future work) while making "slower" or
"wobblier" not pay. Scenarios are the product tracks x perturbations x seeds; perturbations draw start
offsets / headings and actuator noise from the per-row generators, so seeds matter only when a
perturbation is non-zero (or with ``random_start``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from lanenav_gym.errors import ConfigError, check_known_keys, check_positive, read_text


@dataclass(frozen=True)
class Weights:
    """Weights of the objective terms (dimensionless; see the module docstring for the normalisation)."""

    lateral: float = 1.0
    heading: float = 0.2
    speed: float = 0.3
    accum: float = 0.05
    time: float = 0.5
    departure: float = 2.0
    unfinished: float = 20.0
    effort: float = 0.0
    omega: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"objective weight {f.name}", getattr(self, f.name), allow_zero=True)


#: The original scales of the terms (``Objective.scales = "fixed"``): lateral [m] (of the chosen
#: ``Objective.lateral_stat`` statistic), heading [rad], mean |omega| [rad/s], mean |delta omega| [rad/s per step].
FIXED_SCALES: dict[str, float] = {"lateral": 0.1, "heading": 0.05, "omega": 0.2, "effort": 0.01}

#: Lower limits of the baseline scales (``Objective.scales = "baseline"``), so that a baseline that is
#: perfect in one respect does not divide by zero: 1 mm, 1 mrad, 0.01 rad/s, 1e-4 rad/s per step.
SCALE_FLOORS: dict[str, float] = {"lateral": 1e-3, "heading": 1e-3, "omega": 1e-2, "effort": 1e-4}

#: scale choices of ``Objective.scales``
SCALE_CHOICES = ("fixed", "baseline")


def baseline_scales(metrics: Sequence[Mapping[str, Any]], lateral: str = "mae") -> dict[str, float]:
    """Term scales from the default gains' own episodes (``metrics``: their lap-metric dicts): the mean of
    each normalised statistic, floored by ``SCALE_FLOORS``. With them every term of the baseline equals
    its weight on average, so the weights are the relative importance of the terms for this controller,
    profile, mode and speed (errors there span 1 mm to 1 m: a fixed scale fits none of them)."""
    keys = {"lateral": LATERAL_METRICS[lateral], "heading": "mae_heading_true_rad", "omega": "mean_abs_yaw_rate_radps",
            "effort": "mean_abs_delta_omega_radps"}
    out = {}
    for term, key in keys.items():
        vals = [float(m[key]) for m in metrics if m.get(key) is not None and math.isfinite(float(m[key]))]
        out[term] = max(sum(vals) / len(vals) if vals else 0.0, SCALE_FLOORS[term])
    return out


#: lateral statistic of ``Objective.lateral_stat`` -> lap-metrics key
LATERAL_METRICS = {"mae": "mae_lateral_true_m", "rms": "rms_lateral_m", "max": "max_abs_lateral_m"}

#: cost of an episode that violates a hard constraint is at least this (and the candidate is never chosen)
INFEASIBLE_COST = 1e6

_OPS = (">=", "<=", "==", ">", "<")


@dataclass(frozen=True)
class Constraint:
    """A hard limit ``metric OP value`` on one episode's lap metrics (e.g. ``lap_completed>=1``,
    ``max_abs_lateral_m<=0.5``); booleans count as 0/1, a missing (None) metric violates it."""

    metric: str
    op: str
    value: float

    @classmethod
    def parse(cls, text: str) -> Constraint:
        """``METRIC>=VALUE`` (operators ``>= <= > < ==``); ConfigError on bad text or an unknown metric."""
        from lanenav_gym.metrics import METRIC_KEYS

        t = str(text).replace(" ", "")
        for op in _OPS:
            if op in t:
                name, val = t.split(op, 1)
                break
        else:
            raise ConfigError(f"constraint {text!r} must look like METRIC>=VALUE or METRIC<=VALUE "
                              f"(operators {' '.join(_OPS)})")
        known = sorted(set(METRIC_KEYS) | {"off_road", "time_s", "rms_lateral_m",
                                            "mean_abs_delta_omega_radps", "covered_m"})
        check_known_keys("constraint metric", {name: None}, known)
        try:
            v = float(val)
        except ValueError:
            raise ConfigError(f"constraint {text!r}: {val!r} is not a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"constraint {text!r}: the limit must be finite")
        return cls(name, op, v)

    def __str__(self) -> str:
        return f"{self.metric}{self.op}{self.value:g}"

    def ok(self, m: Mapping[str, Any]) -> bool:
        """True if the episode metrics ``m`` satisfy the limit."""
        x = m.get(self.metric)
        if x is None:
            return False
        x = float(x)
        return {">=": x >= self.value, "<=": x <= self.value, ">": x > self.value, "<": x < self.value,
                "==": x == self.value}[self.op]


def load_cost_function(spec: str):
    """The user cost function of ``MODULE:FUNCTION`` (imported; a module not on ``sys.path`` is also looked
    for in the current directory). It is called as ``f(metrics, scenario) -> float`` (see ``Objective``).
    ConfigError names what is wrong."""
    import importlib
    import inspect
    import os
    import sys

    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ConfigError(f"cost function must be given as MODULE:FUNCTION, got {spec!r}")
    mod_name, fn_name = spec.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        cwd = os.getcwd()
        if exc.name != mod_name.split(".")[0] or cwd in sys.path:
            raise ConfigError(f"cost function {spec!r}: cannot import {mod_name!r} ({exc})") from None
        sys.path.append(cwd)
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc2:
            sys.path.remove(cwd)
            raise ConfigError(f"cost function {spec!r}: cannot import module {mod_name!r} ({exc2}); it must be "
                              f"importable (on PYTHONPATH or in the current directory) here and in the "
                              f"workers") from None
    except Exception as exc:  # noqa: BLE001 - the user's module failed while importing
        raise ConfigError(f"cost function {spec!r}: importing {mod_name!r} failed: "
                          f"{type(exc).__name__}: {exc}") from None
    fn = getattr(mod, fn_name, None)
    if fn is None or not callable(fn):
        raise ConfigError(f"cost function {spec!r}: module {mod_name!r} has no function {fn_name!r}")
    try:
        inspect.signature(fn).bind({}, {})
    except TypeError:
        raise ConfigError(f"cost function {spec!r} must accept (metrics, scenario)") from None
    except ValueError:  # no signature (builtins): accept
        pass
    return fn


@dataclass(frozen=True)
class Objective:
    """The whole objective: weights, normalisation, lateral statistic, user cost and hard constraints.

    Attributes:
        weights: term weights (module docstring).
        scales: ``fixed`` (the original ``FIXED_SCALES``: 0.1 m, 0.05 rad, in every mode) or ``baseline``
            (``baseline_scales``: the default gains' own mean statistics on the first generation's
            scenarios of each speed, which ``tuning.runner`` measures and puts in ``reference``).
        reference: the scales in use (``baseline_scales`` keys); required with ``scales = "baseline"``.
        lateral_stat: the lateral statistic of the lateral term: ``mae`` (mean |e_y|), ``rms`` or ``max`` (max |e_y|).
        cost: ``MODULE:FUNCTION`` of a user cost function ``f(metrics, scenario) -> float`` that replaces J:
            ``metrics`` is the episode's full lap-metrics dict (``lanenav_gym.metrics``, plus ``covered_m``),
            ``scenario`` a dict with ``track``, ``perturbation``, ``seed``, ``speed`` [m/s],
            ``distance_m``, ``covered_m`` [m], ``mode`` and ``builtin_cost`` (J of the built-in terms) and
            ``terms`` (its weighted terms). The module must be importable in the workers too.
        require: hard constraints (``Constraint`` texts such as ``lap_completed>=1``); an episode violating
            one costs ``INFEASIBLE_COST`` + J and its candidate is never chosen as the stage's gains.
    """

    weights: Weights = field(default_factory=Weights)
    scales: str = "fixed"
    lateral_stat: str = "mae"
    cost: str | None = None
    require: tuple[str, ...] = ()
    reference: Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.weights, Weights):
            raise ConfigError(f"Objective.weights must be Weights, got {self.weights!r}")
        if self.scales not in SCALE_CHOICES:
            raise ConfigError(f"objective scales must be one of {', '.join(SCALE_CHOICES)}, got {self.scales!r}")
        if self.reference is not None:
            ref = {k: float(v) for k, v in dict(self.reference).items()}
            check_known_keys("objective reference scale", ref, list(FIXED_SCALES))
            for k, v in ref.items():
                check_positive(f"objective reference scale {k}", v)
            object.__setattr__(self, "reference", {**FIXED_SCALES, **ref})
        if self.lateral_stat not in LATERAL_METRICS:
            raise ConfigError(f"objective lateral_stat must be one of {', '.join(LATERAL_METRICS)}, "
                              f"got {self.lateral_stat!r}")
        req = (self.require,) if isinstance(self.require, str) else tuple(self.require)
        object.__setattr__(self, "require", tuple(str(Constraint.parse(r)) for r in req))
        if self.cost is not None:
            load_cost_function(self.cost)

    @property
    def constraints(self) -> tuple[Constraint, ...]:
        """The parsed hard constraints."""
        return tuple(Constraint.parse(r) for r in self.require)


def as_objective(w: Weights | Objective | None) -> Objective:
    """An Objective from Weights (the original objective with them), an Objective, or None (defaults)."""
    if w is None:
        return Objective()
    return w if isinstance(w, Objective) else Objective(weights=w)


_COST_FNS: dict[str, Any] = {}


def episode_cost(m: Mapping[str, Any], distance_m: float, covered_m: float, target_speed: float,
                 objective: Weights | Objective, mode: str = "preset", scenario: Mapping[str, Any] | None = None,
                 ) -> dict[str, Any]:
    """Cost of one episode: ``{"cost", "terms", "violations"}`` (``violations``: the failed constraint
    texts; the cost then is ``INFEASIBLE_COST`` + J)."""
    obj = as_objective(objective)
    terms = cost_terms(m, distance_m, covered_m, target_speed, obj, mode)
    total = terms.pop("total")
    if obj.cost is not None:
        fn = _COST_FNS.get(obj.cost)
        if fn is None:
            fn = _COST_FNS[obj.cost] = load_cost_function(obj.cost)
        sc = {**(scenario or {}), "speed": float(target_speed), "distance_m": float(distance_m),
              "covered_m": float(covered_m), "mode": mode, "builtin_cost": total, "terms": dict(terms)}
        try:
            val = fn({**m, "covered_m": float(covered_m)}, sc)
            user = float(val)
        except (TypeError, ValueError):
            raise ConfigError(f"cost function {obj.cost!r} must return a number, got {val!r}") from None
        terms = {**terms, "user": user}
        total = user if math.isfinite(user) else INFEASIBLE_COST
    mm = {**m, "covered_m": float(covered_m)}
    violations = [str(c) for c in obj.constraints if not c.ok(mm)]
    if violations:
        total = INFEASIBLE_COST + min(total, INFEASIBLE_COST)
    return {"cost": total, "terms": terms, "violations": violations}


def cost_terms(m: Mapping[str, Any], distance_m: float, covered_m: float, target_speed: float,
               w: Weights | Objective, mode: str = "preset") -> dict[str, float]:
    """The weighted terms of J for one row's metrics ``m`` (see module docstring); key ``total`` = J.

    ``w`` is the Weights (original scales, mean |e_y|) or an Objective (its scales and lateral statistic);
    the user cost and constraints are applied by ``episode_cost``. ``mode`` is the simulation mode
    (passed to a user cost function)."""
    obj = as_objective(w)
    w = obj.weights
    if obj.reference is not None:
        sc = obj.reference
    elif obj.scales == "fixed":
        sc = FIXED_SCALES
    else:
        raise ConfigError("objective scales 'baseline' need the baseline's scales (Objective.reference); "
                          "tuning.runner measures them at the start of every speed")
    ideal = distance_m / target_speed
    t_done = m.get("completion_time_s")
    finished = t_done is not None
    if t_done is None:
        t_done = float(m.get("time_s", ideal))
    dist = max(covered_m, 1e-6)
    terms = {
        "lateral": w.lateral * float(m[LATERAL_METRICS[obj.lateral_stat]]) / sc["lateral"],
        "heading": w.heading * float(m["mae_heading_true_rad"]) / sc["heading"],
        "speed": w.speed * abs(float(m["speed_deviation_pct"])) / 10.0,
        "accum": w.accum * float(m["accumulated_heading_rad"]) / (2 * math.pi) * (100.0 / dist),
        "time": w.time * max(t_done - ideal, 0.0) / ideal,
        "departure": w.departure * float(m["lane_departures"]),
        "unfinished": 0.0 if finished else w.unfinished * (1.0 + max(0.0, 1.0 - covered_m / distance_m)),
    }
    if w.omega:
        terms["omega"] = w.omega * float(m["mean_abs_yaw_rate_radps"]) / sc["omega"]
    if w.effort:
        terms["effort"] = w.effort * float(m["mean_abs_delta_omega_radps"]) / sc["effort"]
    total = sum(terms.values())
    terms["total"] = total if math.isfinite(total) else 1e6
    return terms


@dataclass(frozen=True)
class Perturbation:
    """One perturbation family of the scenarios.

    Attributes:
        name: label in the journal and report.
        start_offset_m: start lateral offset drawn uniformly in +-start_offset_m [m].
        start_heading_rad: start heading error drawn uniformly in +-start_heading_rad [rad].
        wheel_noise_std_mps: actuator noise, std of the wheel-speed targets per control period [m/s].
        latency_steps: actuation delay [control periods].
    """

    name: str = "nominal"
    start_offset_m: float = 0.0
    start_heading_rad: float = 0.0
    wheel_noise_std_mps: float = 0.0
    latency_steps: int = 0

    def __post_init__(self) -> None:
        for k in ("start_offset_m", "start_heading_rad", "wheel_noise_std_mps"):
            check_positive(f"perturbation {self.name!r}: {k}", getattr(self, k), allow_zero=True)
        if isinstance(self.latency_steps, bool) or not isinstance(self.latency_steps, int) or self.latency_steps < 0:
            raise ConfigError(f"perturbation {self.name!r}: latency_steps must be an integer >= 0, "
                              f"got {self.latency_steps!r}")

    @property
    def stochastic(self) -> bool:
        """True if the seeds change the episode."""
        return bool(self.start_offset_m or self.start_heading_rad or self.wheel_noise_std_mps)


@dataclass(frozen=True)
class Scenarios:
    """Where candidates are evaluated: tracks x perturbations x ``seeds`` seeds per generation.

    Attributes:
        tracks: track names (``lanenav_gym.tracks.names()``) or CSV paths.
        perturbations: perturbation families (at least one).
        seeds: seeds per candidate and generation (common random numbers: every member of a generation
            sees the same seeds; they change from generation to generation).
        lap_fraction: episode distance as a fraction of the lap (<= 1), or ``laps`` whole laps when 1.
        laps: whole laps per episode when ``lap_fraction == 1``.
        random_start: start at a random station (drawn from the row's seed) instead of the track start.
        flying_start: start at the target speed instead of from rest.
        dt: control period [s]; None = the profile's.
        mode: ``"preset"`` (ground-truth targets); ``"vision"`` is accepted but very slow.
        sim: extra ``SimConfig`` options (e.g. ``{"omega_max": 0.5}``).
        profile: the robot profile candidates are evaluated on (``lanenav_gym.profiles``: ``field``,
            ``ideal`` or a TOML path).
        randomize: draw the profile's uncertain parameters (those with a range) per row, uniformly in
            their ranges: sample k is keyed by the k-th seed, so every candidate of a generation meets the
            same robots (``tuning.robust``).
        risk: how a candidate's per-episode costs combine: ``mean`` or ``cvar:A`` (the mean of the worst
            fraction A: robust gains).
    """

    tracks: tuple[str, ...] = ("ai-formula",)
    perturbations: tuple[Perturbation, ...] = (Perturbation(),)
    seeds: int = 1
    lap_fraction: float = 1.0
    laps: int = 1
    random_start: bool = False
    flying_start: bool = False
    dt: float | None = None
    mode: str = "preset"
    sim: Mapping[str, Any] = field(default_factory=dict)
    profile: str = "field"
    randomize: bool = False
    risk: str = "mean"

    def __post_init__(self) -> None:
        tr = tuple(self.tracks)
        if not tr:
            raise ConfigError("Scenarios.tracks must name at least one track")
        object.__setattr__(self, "tracks", tuple(str(t) for t in tr))
        pert = tuple(self.perturbations)
        if not pert:
            raise ConfigError("Scenarios.perturbations must hold at least one perturbation")
        names = [p.name for p in pert]
        if len(set(names)) != len(names):
            raise ConfigError(f"perturbation names must be unique, got {names}")
        object.__setattr__(self, "perturbations", pert)
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ConfigError(f"Scenarios.seeds must be an integer >= 1, got {self.seeds!r}")
        lf = float(self.lap_fraction)
        if not (0.0 < lf <= 1.0):
            raise ConfigError(f"Scenarios.lap_fraction must be in (0, 1], got {self.lap_fraction!r}")
        object.__setattr__(self, "lap_fraction", lf)
        if isinstance(self.laps, bool) or not isinstance(self.laps, int) or self.laps < 1:
            raise ConfigError(f"Scenarios.laps must be an integer >= 1, got {self.laps!r}")
        if self.dt is not None:
            check_positive("Scenarios.dt", self.dt)
        from lanenav_gym import profiles
        from tuning.robust import parse_risk

        if not isinstance(self.profile, str):
            raise ConfigError(f"Scenarios.profile must be a profile name or TOML path, got {self.profile!r}")
        prof = profiles.load(self.profile)   # ConfigError names an unknown profile or a bad file
        if not isinstance(self.randomize, bool):
            raise ConfigError(f"Scenarios.randomize must be true or false, got {self.randomize!r}")
        if self.randomize and not prof.ranges:
            raise ConfigError(f"Scenarios.randomize needs uncertain parameters, but profile {prof.name!r} "
                              f"has none (no 'range' entries)")
        parse_risk(self.risk)
        if self.mode not in ("preset", "vision"):
            raise ConfigError(f"Scenarios.mode must be 'preset' or 'vision', got {self.mode!r}")
        reserved = {"track", "target_speed", "dt", "laps", "mode", "start_offset_m", "start_heading_rad",
                    "random_start", "initial_speed", "max_time_s", "profile"}
        bad = sorted(set(self.sim) & reserved)
        if bad:
            raise ConfigError(f"Scenarios.sim may not set {bad}: they are scenario fields")
        object.__setattr__(self, "sim", dict(self.sim))

    @property
    def groups(self) -> list[tuple[str, Perturbation]]:
        """(track, perturbation) pairs: one batched simulation each."""
        return [(t, p) for t in self.tracks for p in self.perturbations]

    @property
    def per_candidate(self) -> int:
        """Episodes per candidate and generation = tracks x perturbations x seeds."""
        return len(self.tracks) * len(self.perturbations) * self.seeds

    def with_seeds(self, seeds: int) -> Scenarios:
        """A copy with another number of seeds."""
        return dataclasses.replace(self, seeds=int(seeds))

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-friendly dict (``from_dict`` inverts it)."""
        d = dataclasses.asdict(self)
        d["tracks"] = list(self.tracks)
        d["perturbations"] = [dataclasses.asdict(p) for p in self.perturbations]
        d["sim"] = dict(self.sim)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenarios:
        """Build from a mapping (unknown keys raise ConfigError with suggestions)."""
        d = dict(d)
        _check_keys("scenarios", d, [f.name for f in dataclasses.fields(cls)])
        if "perturbations" in d:
            perts = []
            for i, p in enumerate(d["perturbations"]):
                if not isinstance(p, Mapping):
                    raise ConfigError(f"perturbations[{i}] must be a table, got {p!r}")
                _check_keys(f"perturbations[{i}]", p, [f.name for f in dataclasses.fields(Perturbation)])
                perts.append(Perturbation(**{"name": f"p{i}", **p}))
            d["perturbations"] = tuple(perts)
        if "tracks" in d:
            t = d["tracks"]
            d["tracks"] = (t,) if isinstance(t, str) else tuple(t)
        return cls(**d)


def _check_keys(where: str, d: Mapping[str, Any], allowed: Sequence[str]) -> None:
    check_known_keys(f"{where} option", d, allowed)


def weights_from_dict(d: Mapping[str, Any]) -> Weights:
    """Weights from a mapping (unknown keys raise ConfigError)."""
    _check_keys("objective", d, [f.name for f in dataclasses.fields(Weights)])
    return Weights(**d)


#: keys of the ``[objective]`` TOML table that are not weights
OBJECTIVE_OPTIONS = ("scales", "lateral_stat", "cost", "require")


#: top-level tables of a tuning TOML file
TOML_TABLES = ("tune", "objective", "scenarios", "bounds", "fixed")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a tuning TOML file (tables ``[tune]``, ``[objective]``, ``[scenarios]`` with
    ``[[scenarios.perturbations]]``, ``[bounds]`` name = [low, high(, scale)], ``[fixed]``)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    p = Path(path)
    try:
        data = tomllib.loads(read_text(p, "tuning config file"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    _check_keys(f"{p}: top-level table", data, TOML_TABLES)
    for k in data:
        if not isinstance(data[k], Mapping):
            raise ConfigError(f"{p}: [{k}] must be a table")
    return data
