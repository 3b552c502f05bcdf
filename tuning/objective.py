"""The tuning objective (lower is better) and the scenarios it is evaluated on.

Cost of one evaluation (one gain set driving one episode of one scenario), from its lap metrics
(``lanenav_gym.metrics``) and the distance it covered::

    J =  w_lateral      * mae_lateral_m / 0.1 m                  (mean |e_y|, in units of 10 cm)
       + w_heading      * mae_heading_rad / 0.05 rad             (mean |e_psi|)
       + w_speed        * |speed_deviation_pct| / 10 %           (v_t - mean v, relative)
       + w_accum        * accumulated_heading_rad / (2 pi rad per 100 m) * (100 m / distance)
       + w_time         * (t_done - D / v_t) / (D / v_t)         (time over the ideal, relative)
       + w_departure    * lane_departures                        (times the centre left the lane)
       + w_unfinished   * (1 + remaining fraction of D)          (episode ended before D: off road / timeout)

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

from lanenav_gym.errors import ConfigError, check_known_keys, check_positive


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

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive(f"objective weight {f.name}", getattr(self, f.name), allow_zero=True)


def cost_terms(m: Mapping[str, Any], distance_m: float, covered_m: float, target_speed: float,
               w: Weights) -> dict[str, float]:
    """The weighted terms of J for one row's metrics ``m`` (see module docstring); key ``total`` = J."""
    ideal = distance_m / target_speed
    t_done = m.get("completion_time_s")
    finished = t_done is not None
    if t_done is None:
        t_done = float(m.get("time_s", ideal))
    dist = max(covered_m, 1e-6)
    terms = {
        "lateral": w.lateral * float(m["mae_lateral_m"]) / 0.1,
        "heading": w.heading * float(m["mae_heading_rad"]) / 0.05,
        "speed": w.speed * abs(float(m["speed_deviation_pct"])) / 10.0,
        "accum": w.accum * float(m["accumulated_heading_rad"]) / (2 * math.pi) * (100.0 / dist),
        "time": w.time * max(t_done - ideal, 0.0) / ideal,
        "departure": w.departure * float(m["lane_departures"]),
        "unfinished": 0.0 if finished else w.unfinished * (1.0 + max(0.0, 1.0 - covered_m / distance_m)),
    }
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
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"tuning config file not found: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    _check_keys(f"{p}: top-level table", data, TOML_TABLES)
    for k in data:
        if not isinstance(data[k], Mapping):
            raise ConfigError(f"{p}: [{k}] must be a table")
    return data
