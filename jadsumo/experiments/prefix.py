"""A JAD run started from its no-JAD twin at its trigger, instead of from 0.

With a trigger dispatch (``jad.dispatch = "trigger"``) the AbV is an ordinary vehicle of the
stream: until the trigger fires, the JAD run and its twin have the same vehicles, the same truth
and the same loop data, and the controller only reads them. In the paper set the trigger fires
at about 1 960 s of 7 200 s on average, so about a quarter of every JAD run repeats its twin.

The twin writes a checkpoint at the end of every loop period (:mod:`jadsumo.sim.checkpoint`).
The JAD run then (:func:`start_point`):

1. replays its own estimator and controller on the twin's ``detectors.parquet`` (the loop data
   it would have been fed: the same loops, noise and faults, bit for bit) period by period,
   until the trigger fires at the end of period t_f (or, if it never fires, to the end);
2. rebuilds its recorder from the twin's tables up to t_f
   (:meth:`~jadsumo.sim.recorder.Recorder.from_tables`) and starts a new SUMO from the twin's
   state at t_f;
3. after its run, puts the twin's elements up to t_f in front of its own in SUMO's
   ``tripinfo.xml`` and ``e1.xml`` (:func:`splice_sumo_outputs`). Its ``sumo.log`` is its own:
   it records the state loaded. ``scenario.toml``'s ``provenance.started_from`` names the twin
   and t_f.

Every table, ``metrics.json`` (but the wall times) and SUMO's tripinfo and E1 elements equal
those of the run from 0 (tested). A run that cannot share (:func:`shares_prefix`: a fixed
dispatch, FCD output, loops or outputs other than the twin's) or whose twin left no finished
checkpoint folder runs from 0.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from jadsumo.control.registry import Controller
from jadsumo.estimation.periodic import PeriodicEstimation, loop_periods
from jadsumo.rundir import read_table
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.checkpoint import Restart, saved_steps
from jadsumo.sim.network import loop_chainages, loop_ids
from jadsumo.sim.recorder import Recorder
from jadsumo.sim.sumo_files import E1_FILE, TRIPINFO

__all__ = ["TwinStart", "replay_to_dispatch", "shares_prefix", "splice_sumo_outputs", "start_point"]


@dataclass(frozen=True)
class TwinStart:
    """Where a JAD run may start from: its twin's complete run directory and the folder of the
    twin's checkpoints."""

    twin: Path
    checkpoints: Path


def shares_prefix(scenario: Scenario, twin: Scenario) -> bool:
    """Whether the JAD run of ``scenario`` is ``twin``'s run until its trigger: a trigger
    dispatch, no FCD output (SUMO's Parquet file is not spliced), and the twin the same
    scenario but for the controller, the estimator and the CTM it runs on."""
    j = scenario.jad
    if not j.enabled or j.dispatch != "trigger" or scenario.output.fcd_period_s > 0:
        return False
    try:
        same = dataclasses.replace(
            twin, jad=j, estimation=scenario.estimation, ctm=scenario.ctm, name=scenario.name
        )
    except ScenarioError:
        return False
    return same == scenario


def replay_to_dispatch(
    detectors: pd.DataFrame, estimation: PeriodicEstimation, jad: Controller
) -> float | None:
    """Feed ``detectors`` (a twin's loop data) to ``estimation`` and ``jad`` period by period,
    as the clock does while no AbV is on the road, until the trigger fires; returns the end of
    that period [s], or None if it never fires (both are then fed every period)."""
    for t_end, flow, occupancy in loop_periods(detectors):
        estimation.period(t_end, flow, occupancy)
        jad.on_period(t_end, None, None)
        if jad.awaiting_vehicle:
            return t_end
    return None


def start_point(
    scenario: Scenario, start: TwinStart, estimation: PeriodicEstimation, jad: Controller
) -> Restart | None:
    """Where the JAD run of ``scenario`` starts (see the module docstring), with
    ``estimation`` and ``jad`` fed up to there; None (and neither fed) when the twin is not a
    complete run directory yet or its checkpoints do not cover every loop period: the run
    then starts from 0."""
    dt = scenario.sumo_step_s
    every = round(scenario.detectors.period_s / dt)
    n_steps = round(scenario.duration_s / dt)
    steps = saved_steps(start.checkpoints)
    if not (start.twin / "metrics.json").is_file():  # the twin not finished (or renamed) yet
        return None
    if not set(range(every, n_steps + 1, every)) <= set(steps):
        return None
    det = read_table(start.twin / "detectors.parquet")
    t_f = replay_to_dispatch(det, estimation, jad)
    k = steps[-1] if t_f is None else round(t_f / dt)
    tables = (
        read_table(start.twin / "trajectories.parquet"),
        det,
        read_table(start.twin / "travel_times.parquet"),
    )
    rec = Recorder.from_tables(
        scenario, loop_chainages(scenario), loop_ids(scenario), tables, k * dt
    )
    return Restart(start.checkpoints, k, rec)


#: the time that places each element of SUMO's file before or after the start, and whether an
#: element at exactly the start's time is before it. SUMO stamps a vehicle's arrival with the
#: start of the step it is removed in, so the twin wrote one of arrival = t after saving its
#: state at t (its ``getArrivedIDList`` lists it a step later, as the recorder books it): that
#: one is the new SUMO's to write. An E1 interval ending at t was written before the save.
_TIME = {TRIPINFO: ("arrival", False), E1_FILE: ("end", True)}
_ELEMENT = {TRIPINFO: "<tripinfo ", E1_FILE: "<interval "}


def _split(text: str, element: str) -> tuple[list[str], list[str], list[str]]:
    """SUMO's output file as (the lines before the first element, the element lines, the lines
    after); every element must be one self-closing line, as SUMO writes them here."""
    lines = text.splitlines(keepends=True)
    idx = [i for i, line in enumerate(lines) if line.lstrip().startswith(element)]
    if not idx:
        last_open = max(i for i, line in enumerate(lines) if line.strip().startswith("<"))
        return lines[:last_open], [], lines[last_open:]  # just the root's closing tag
    lo, hi = idx[0], idx[-1] + 1
    body = lines[lo:hi]
    if len(body) != len(idx) or not all(line.rstrip().endswith("/>") for line in body):
        raise ValueError(f"{element.strip()} elements are not one self-closing line each")
    return lines[:lo], body, lines[hi:]


def _time(line: str, attr: str) -> float:
    m = re.search(rf' {attr}="([^"]+)"', line)
    if m is None:
        raise ValueError(f"no {attr}= in {line.strip()[:80]!r}")
    return float(m.group(1))


def splice_sumo_outputs(twin_sumo: Path, own_sumo: Path, t_s: float) -> None:
    """Put the twin's ``tripinfo.xml`` and ``e1.xml`` elements written before its state at
    ``t_s`` (a vehicle's arrival before ``t_s``, an interval ending by it: :data:`_TIME`) in
    front of the run's own, which are all later; the run's own header and closing tag stay."""
    for name, (attr, at_start_before) in _TIME.items():
        own_path = own_sumo / name
        head, own, tail = _split(own_path.read_text("utf-8"), _ELEMENT[name])
        _, twin, _ = _split((twin_sumo / name).read_text("utf-8"), _ELEMENT[name])
        cut = t_s + 1e-6 if at_start_before else t_s - 1e-6
        early = [line for line in twin if _time(line, attr) <= cut]
        if any(_time(line, attr) <= cut for line in own):
            raise ValueError(f"{own_path}: an element ends before the start at {t_s:g} s")
        own_path.write_text("".join(head + early + own + tail), "utf-8")
