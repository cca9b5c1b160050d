"""The scenario schema: the TOML contract of DESIGN.md as frozen dataclasses, with defaults,
and the typed build of a :class:`Scenario` from a plain dict.

One dataclass per TOML section (:data:`SECTIONS`) plus the top-level fields (:data:`TOP_LEVEL`),
gathered in :class:`Scenario`; the defaults are the paper's set-up. :func:`build_scenario`
coerces a TOML dict to the field types and validates the result
(:func:`jadsumo.scenario.validation.validate`); every problem is a
:class:`~jadsumo.scenario.errors.ScenarioError`. Reading a scenario (presets, ``base =``
layering, ``--set`` overrides) is :mod:`jadsumo.scenario.loading`.

Edge units (veh/km, veh/h, percent) live only in field names that say so; the helpers in
:mod:`jadsumo.units` convert.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from jadsumo.scenario.coerce import coerce_value
from jadsumo.scenario.errors import ScenarioError, did_you_mean
from jadsumo.scenario.model_sections import CTM, JAD, Estimation, Output
from jadsumo.scenario.preset_files import preset_data
from jadsumo.scenario.validation import validate

__all__ = [
    "SECTIONS",
    "TOP_LEVEL",
    "Demand",
    "Detectors",
    "Driver",
    "Road",
    "Scenario",
    "Sumo",
    "build_scenario",
    "field_names",
    "set_dotted",
]


@dataclass(frozen=True)
class Road:
    """The corridor: a single-lane freeway section with a sag (paper eq. 1, §IV-A), or with
    the elevation of a profile file or of a route through a SUMO network.

    Positions are horizontal chainage [m] from the entrance (p_en = 0); the truth model's
    gradient table G(p) and the sags are :mod:`jadsumo.truth.profile`'s.
    """

    length_m: float = 10000.0  # to the exit p_ex [m]
    sag_begin_m: float = 8600.0  # p_sb [m]: the grade is grade_down up to here
    sag_end_m: float = 8900.0  # p_se [m]: the grade is grade_up beyond here
    grade_down: float = -0.005  # G_d (fraction: -0.005 = -0.5 %)
    grade_up: float = 0.03  # G_u (fraction: 0.03 = +3 %)
    # or a road from a file (the four sag fields above then stay at their defaults): the
    # elevation along the chainage, from which the gradient and the sags are found
    # (jadsumo.scenario.road_files); the road is the file's first length_m metres
    profile_file: str = ""  # a CSV of chainage_m, elevation_m rows ("" = the parametric sag)
    net_file: str = ""  # a SUMO network with elevation (z); the road follows route_edges
    route_edges: tuple[str, ...] = ()  # the single-lane edges of net_file, entrance to exit

    @property
    def from_file(self) -> bool:
        """True for a road read from ``profile_file`` or ``net_file`` (not the parametric sag)."""
        return bool(self.profile_file or self.net_file)

    @property
    def sag_curvature_per_m(self) -> float:
        """Rate of change of the gradient inside the sag, (G_u - G_d)/(p_se - p_sb) [1/m]."""
        return (self.grade_up - self.grade_down) / (self.sag_end_m - self.sag_begin_m)


@dataclass(frozen=True)
class Demand:
    """Piecewise-linear mean inflow at the entrance; arrivals are random (seeded) or even."""

    # the breakpoint times: from 0, strictly increasing
    time_s: tuple[float, ...] = (0.0, 600.0, 1200.0, 3000.0, 3600.0, 7200.0)
    # the mean inflow at each breakpoint (linear in between, constant after the last)
    flow_veh_h: tuple[float, ...] = (1200.0, 1200.0, 2000.0, 2000.0, 1100.0, 1100.0)
    arrivals: Literal["poisson", "uniform"] = "poisson"  # seeded Poisson, or evenly spaced


@dataclass(frozen=True)
class Driver:
    """Truth car-following: IDM+ with gradient and gradient compensation (paper eqs. 2-6).

    The truth model (:mod:`jadsumo.truth.idm`, :mod:`jadsumo.truth.kernel`) takes this section
    as it is (SI; defaults: IDM+ authors, paper); after a mid-run change it takes
    ``dataclasses.replace(driver, T_s=..., v_des_mps=...)`` (:mod:`jadsumo.truth.drivers`).
    """

    v_des_mps: float = 27.0  # desired speed v_des [m/s]
    alpha_mps2: float = 1.25  # maximum acceleration α [m/s²]
    beta_mps2: float = 2.09  # comfortable deceleration β [m/s²]
    delta: float = 4.0  # free-road acceleration exponent δ [-]
    s0_m: float = 3.0  # standstill (jam) gap s_0 [m]
    T_s: float = 1.2  # desired time headway T [s]
    length_m: float = 4.0  # vehicle length [m] (turns positions into gaps)
    theta_mps2: float = 9.81  # gradient sensitivity θ [m/s²] (proposed default: gravity)
    lambda_per_s: float = 2e-4  # maximum gradient-compensation rate λ [1/s]
    step_s: float = 0.01  # the truth step Δt_vt [s] (the paper's): the co-simulation's clock
    model: Literal["idm+", "idm"] = "idm+"  # eq. 3 (min form) or IDM (Treiber 2000, sum form)
    # traffic characteristics that change mid-run (e.g. rain): from each time change_at_s[i]
    # on, every driver (the AbV too, whenever it drives by IDM+) uses the desired time headway
    # T_after_s[i] and the desired speed v_des_after_mps[i]; the other parameters stay. The
    # three lists run in parallel (piecewise constant, like [demand]); empty = no change.
    change_at_s: tuple[float, ...] = ()  # the times of the changes
    T_after_s: tuple[float, ...] = ()  # T from each change on
    v_des_after_mps: tuple[float, ...] = ()  # v_des from each change on


@dataclass(frozen=True)
class Sumo:
    """SUMO's step: the truth integrates at ``driver.step_s`` in between (:mod:`jadsumo.sim.clock`).
    0: ``driver.step_s`` (full-step mode). At the default 0.1 s the section is left out of
    :meth:`Scenario.to_dict`."""

    step_s: float = 0.1  # Δt_SUMO [s]: a whole multiple of driver.step_s; 0 = driver.step_s


@dataclass(frozen=True)
class Detectors:
    """Induction loops (E1) every ``spacing_m``, aggregated every ``period_s``."""

    spacing_m: float = 500.0  # between loops, from the entrance (p = 0) to the exit
    period_s: float = 60.0  # the observation period ΔT_m: one estimator analysis each
    flow_noise_sd_veh_h: float = 0.0  # seeded Gaussian noise on the reported flows
    occupancy_noise_sd_pct: float = 0.0  # seeded Gaussian noise on the reported occupancies
    end_offset_m: float = 10.0  # the entrance loop sits this far in (inserted vehicles cross it)
    # a loop fault (seeded noise above is separate): the loops at ``fault_loops_m`` (nominal
    # chainages) return nothing ("dropout", NaN fed: left out by the estimator), NaN values
    # ("nan"), or repeat their last good values ("stuck") in the periods ending in
    # (fault_from_s, fault_until_s]; detectors.parquet marks them in its `fault` column
    fault: Literal["none", "dropout", "nan", "stuck"] = "none"  # the kind of loop fault
    fault_loops_m: tuple[float, ...] = ()  # the faulty loops' nominal chainages
    fault_from_s: float = 0.0  # the fault window (fault_from_s, fault_until_s]: start
    fault_until_s: float = 0.0  # the fault window's end


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario: every way of building one (``Scenario(...)``,
    :func:`dataclasses.replace`, :meth:`replace`, :meth:`preset`,
    :func:`~jadsumo.scenario.loading.load_scenario`) checks it, and a bad field raises
    :class:`~jadsumo.scenario.errors.ScenarioError` with the same one-line message as the
    command line."""

    name: str = "default"  # the run's name (its default directory: runs/<name>)
    seed: int = 1  # every random stream (arrivals, loop noise) derives from it
    duration_s: float = 7200.0  # simulated time
    road: Road = field(default_factory=Road)
    demand: Demand = field(default_factory=Demand)
    driver: Driver = field(default_factory=Driver)
    sumo: Sumo = field(default_factory=Sumo)
    detectors: Detectors = field(default_factory=Detectors)
    ctm: CTM = field(default_factory=CTM)
    estimation: Estimation = field(default_factory=Estimation)
    jad: JAD = field(default_factory=JAD)
    output: Output = field(default_factory=Output)

    def __post_init__(self) -> None:
        validate(self)

    @classmethod
    def preset(cls, name: str, overrides: dict[str, Any] | None = None) -> Scenario:
        """The packaged preset ``name`` (see :func:`~jadsumo.scenario.preset_files.list_presets`),
        with ``{"section.key": value}`` overrides applied as in :meth:`replace`."""
        data = preset_data(name)
        for key, value in (overrides or {}).items():
            set_dotted(data, key, value)
        return build_scenario(data)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a plain TOML-ready dict (tuples become lists)."""

        def conv(obj: Any) -> Any:
            if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
                return {f.name: conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
            if isinstance(obj, tuple):
                return [conv(x) for x in obj]
            return obj

        out: dict[str, Any] = conv(self)
        for name in OPTIONAL_SECTIONS:
            if getattr(self, name) == SECTIONS[name]():
                del out[name]
        return out

    def replace(self, overrides: dict[str, Any]) -> Scenario:
        """A new validated scenario with ``{"section.key": value}`` overrides applied."""
        data = self.to_dict()
        for key, value in overrides.items():
            set_dotted(data, key, value)
        return build_scenario(data)

    @property
    def sumo_step_s(self) -> float:
        """SUMO's step Δt_SUMO [s]: ``sumo.step_s``, or the truth step when that is 0."""
        return self.sumo.step_s or self.driver.step_s

    @property
    def loop_positions_m(self) -> tuple[float, ...]:
        """Nominal loop chainages [m]: every ``spacing_m`` from the entrance to the exit."""
        n = round(self.road.length_m / self.detectors.spacing_m)
        return tuple(k * self.detectors.spacing_m for k in range(n + 1))


SECTIONS: dict[str, type] = {
    "road": Road,
    "demand": Demand,
    "driver": Driver,
    "sumo": Sumo,
    "detectors": Detectors,
    "ctm": CTM,
    "estimation": Estimation,
    "jad": JAD,
    "output": Output,
}
TOP_LEVEL = ("name", "seed", "duration_s")
OPTIONAL_SECTIONS = ("sumo",)  # left out of Scenario.to_dict at their defaults


def field_names(section: str | None = None) -> list[str]:
    """Every field as ``section.name`` (the top-level ones bare), or one section's."""
    names = [] if section else list(TOP_LEVEL)
    for s, cls in SECTIONS.items():
        if section in (None, s):
            names += [f"{s}.{f.name}" for f in dataclasses.fields(cls)]
    return names


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    if len(parts) == 1:
        if parts[0] not in TOP_LEVEL:
            raise ScenarioError(
                f"{key}: unknown field; top-level fields are {', '.join(TOP_LEVEL)}, "
                f"sections are {', '.join(SECTIONS)}{did_you_mean(key, field_names())}"
            )
        data[parts[0]] = value
        return
    if len(parts) != 2 or parts[0] not in SECTIONS:
        hint = did_you_mean(key, field_names())
        raise ScenarioError(f"{key}: unknown field; sections are {', '.join(SECTIONS)}{hint}")
    section, name = parts
    allowed = [f.name for f in dataclasses.fields(SECTIONS[section])]
    if name not in allowed:
        hint = did_you_mean(key, field_names())
        raise ScenarioError(
            f"{key}: unknown field; allowed in [{section}]: {', '.join(allowed)}{hint}"
        )
    data.setdefault(section, {})[name] = value


def _build_section(name: str, cls: type, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ScenarioError(f"[{name}]: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        key = f"{name}.{unknown[0]}"
        hint = did_you_mean(key, field_names())
        raise ScenarioError(
            f"{key}: unknown field; allowed in [{name}]: {', '.join(allowed)}{hint}"
        )
    kwargs = {k: coerce_value(f"{name}.{k}", v, hints[k]) for k, v in data.items()}
    return cls(**kwargs)


def build_scenario(data: dict[str, Any]) -> Scenario:
    unknown = sorted(set(data) - set(TOP_LEVEL) - set(SECTIONS))
    if unknown:
        hint = did_you_mean(unknown[0], [*TOP_LEVEL, *SECTIONS, *field_names()])
        raise ScenarioError(
            f"{unknown[0]}: unknown field; top-level fields are {', '.join(TOP_LEVEL)}, "
            f"sections are {', '.join(SECTIONS)}{hint}"
        )
    hints = typing.get_type_hints(Scenario)
    kwargs: dict[str, Any] = {}
    for key in TOP_LEVEL:
        if key in data:
            kwargs[key] = coerce_value(key, data[key], hints[key])
    for name, cls in SECTIONS.items():
        if name in data:
            kwargs[name] = _build_section(name, cls, data[name])
    return Scenario(**kwargs)  # validated by Scenario.__post_init__
