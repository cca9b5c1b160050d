"""The co-simulation clock: one loop, one owner of time.

Every Δt_vt (``driver.step_s``) the truth model (IDM+ with gradient, :mod:`jadsumo.truth.kernel`)
computes every vehicle's next speed and position from the current state; SUMO steps every
Δt_SUMO (``sumo.step_s``, a whole multiple), moving the vehicles by the speeds imposed on it,
inserting new ones and removing those that reached the exit. Every truth step the loops are
measured on the mirrored positions (:mod:`jadsumo.truth.loops`); every ΔT_m their period's
readings pass the loops' measurement model (:class:`jadsumo.truth.loops.LoopMeasurement`) to the
estimator and, with SUMO's own E1 readings for cross-checking, to the recorder; every
``output.trajectory_period_s`` the recorder samples the trajectories.

Time is an integer SUMO-step counter k (t = k·Δt_SUMO) and a truth-step counter
(k·sub + m, sub = Δt_SUMO/Δt_vt), so the periodic tasks fire on exact multiples.

The platoon mirror (:class:`jadsumo.sim.platoon.Platoon`): on a single lane vehicles never
overtake, so front to back is the insertion order. Full-step mode (Δt_SUMO = Δt_vt): the kernel
advances the mirror by SUMO's own Euler update of an imposed speed (pos += v·Δt), so the mirror
is SUMO's state bit for bit (``max_sync_error_m`` = 0.0) and a speed is sent only when it
changes (``setSpeed`` holds). Sub-stepped mode (:mod:`jadsumo.sim.substep`): compiled calls
integrate ``sub`` truth steps (fuel, the AbV's held command and the loops at each), then each
vehicle is sent (p_truth - p_SUMO)/Δt_SUMO, the one speed whose SUMO update lands on the
truth's position; SUMO's state then equals the truth's positions to round-off and its speeds
are the speeds sent. Once per loop period the clock reads SUMO's state and checks it
(:func:`jadsumo.sim.platoon.sync_errors`, above round-off the run fails); insertions happen at
SUMO steps.
"""

from __future__ import annotations

from time import perf_counter as clock

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from jadsumo.control.abv_plan import ABV_ID
from jadsumo.control.registry import Controller
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.interrupts import raise_if_stop_requested
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.checkpoint import CheckpointWriter, Restart, restart_command, restore
from jadsumo.sim.hooks import SimHooks
from jadsumo.sim.network import ABV_RGBA, NetworkFiles, loop_chainages, loop_ids
from jadsumo.sim.platoon import Platoon, sync_errors
from jadsumo.sim.recorder import Recorder
from jadsumo.sim.stats import RunStats, Timings
from jadsumo.sim.substep import sub_steps
from jadsumo.sim.sumo import SumoSession
from jadsumo.truth.drivers import driver_schedule
from jadsumo.truth.kernel import advance_platoon, idm_step_accel, kernel_driver
from jadsumo.truth.loops import LoopMeasurement, LoopMeter
from jadsumo.truth.profile import grade_table


def simulate(
    scenario: Scenario,
    files: NetworkFiles,
    command: list[str],
    *,
    progress: bool = True,
    record: bool = True,
    sumo_drives: bool = False,
    estimation: PeriodicEstimation | None = None,
    jad: Controller | None = None,
    hooks: SimHooks | None = None,
    checkpoints: CheckpointWriter | None = None,
    restart: Restart | None = None,
) -> tuple[Recorder, RunStats, Timings]:
    """Run the co-simulation of ``scenario`` and return what it recorded.

    Args:
        scenario: the validated scenario.
        files: the network written by :func:`jadsumo.sim.network.build_network`.
        command: the SUMO command (:func:`jadsumo.sim.sumo.sumo_command`).
        progress: show a progress bar (only on a TTY, and only after 2 s).
        record: keep trajectories (the benchmark switches this off).
        sumo_drives: impose nothing and let SUMO's own car-following model (the vType's IDM)
            drive; used to check the harness against SUMO's IDM.
        estimation: fed with every loop period's data (as the loops report it, noise included)
            at the end of the period.
        jad: the JAD controller: predicts after every analysis, commands the AbV every
            control step.
        hooks: called at the start, when the AbV enters (with its id), every loop period and
            at the end
            (the replay in sumo-gui draws the view with them); they must not change traffic.
        checkpoints: writes a checkpoint after the steps it asks for (a twin's loop periods;
            :mod:`jadsumo.sim.checkpoint`), and marks its folder finished at the end.
        restart: start after its step from its checkpoint instead of from 0 (``estimation``
            and ``jad`` must already stand where they stood then).
    """
    dt = scenario.sumo_step_s
    n_steps = round(scenario.duration_s / dt)  # SUMO steps
    bar = tqdm(
        total=scenario.duration_s, unit="s", disable=not progress or None, delay=2.0,
        mininterval=0.5, desc=scenario.name, leave=False,
    )  # fmt: skip
    if restart is not None:
        command = restart_command(command, restart, dt)
    with SumoSession(command) as sim:
        if hooks is not None:
            hooks.on_start(sim)
        run = CoSimulation(
            scenario, files, sim, record=record, sumo_drives=sumo_drives,
            estimation=estimation, jad=jad, hooks=hooks,
        )  # fmt: skip
        k0 = 0
        if restart is not None:
            restore(run, restart)
            k0 = restart.k
            bar.update(k0 * dt)
        for k in range(k0, n_steps):
            run.step(k)
            if checkpoints is not None and (k + 1) % checkpoints.every == 0:
                checkpoints.save(run, k + 1)
            if (k + 1) % 100 == 0:
                bar.update(100 * dt)  # simulated seconds
                raise_if_stop_requested()  # one that a C callback swallowed
        if checkpoints is not None:
            checkpoints.finish()
        run.rec.pending = sim.pending_count()
        if hooks is not None:
            hooks.on_end(sim, n_steps * dt)
    bar.close()
    return run.rec, run.stats, run.tm


class CoSimulation:
    """The state of one run inside its SUMO session, with one method per task of a step.

    :meth:`step` is SUMO's step k -> k+1 (t = k·Δt_SUMO), made of ``sub`` = Δt_SUMO/Δt_vt
    truth steps; the periodic tasks fire on exact multiples of k, the control step on
    multiples of the truth step's counter. Build it after ``hooks.on_start``;
    :func:`simulate` drives it.
    """

    def __init__(
        self,
        scenario: Scenario,
        files: NetworkFiles,
        sim: SumoSession,
        *,
        record: bool,
        sumo_drives: bool,
        estimation: PeriodicEstimation | None,
        jad: Controller | None,
        hooks: SimHooks | None,
    ) -> None:
        self.scenario, self.sim, self.sumo_drives = scenario, sim, sumo_drives
        self.estimation, self.jad, self.hooks = estimation, jad, hooks
        self.dt = dt = scenario.driver.step_s
        self.dt_sumo = dts = scenario.sumo_step_s
        self.sub = round(dts / dt)  # truth steps per SUMO step (1: full-step mode)
        self.every_traj = round(scenario.output.trajectory_period_s / dts)
        self.every_det = round(scenario.detectors.period_s / dts)
        self.every_sync = self.every_det  # compare the mirror with SUMO's once per loop period
        self.every_ctrl = round(scenario.jad.control_step_s / dt)  # in truth steps
        self.changes = driver_schedule(scenario)  # [(first step, params)]; the [driver] changes
        self.kdriver = kernel_driver(self.changes.pop(0)[1])
        self.geom = geom = files.geometry
        # grade as a function of lane position: both maps are linear between the shape points,
        # so interpolating this table is exact
        table_chainage, self.table_grade = grade_table(scenario.road)
        self.table_lane = geom.to_lane_pos(table_chainage)
        self.det_ids = loop_ids(scenario)
        s = scenario
        self.rec = Recorder(s, loop_chainages(s), self.det_ids, record_trajectories=record)
        self.measurement = LoopMeasurement(s.detectors, s.loop_positions_m, s.seed)
        self.meter = LoopMeter(sim.loop_positions(self.det_ids), scenario.driver.length_m)
        self.stats, self.tm, self.plat = RunStats(), Timings(), Platoon()
        self.abv_on_road = False
        # the current AbV's SUMO id: the extra vehicle of a fixed dispatch, or (trigger
        # dispatch) the first vehicle to enter after the controller's trigger last fired
        self.abv_id: str | None = ABV_ID if scenario.jad.extra_vehicle else None
        # the AbV's commanded acceleration (held over a control step), and its chainage and
        # mode at the last control step
        self.abv_a: float | None = None
        self.x_abv = 0.0
        self.mode = "free"

    def step(self, k: int) -> None:
        """SUMO's step from t = k·Δt_SUMO to (k + 1)·Δt_SUMO and the tasks due at its end."""
        t0 = clock()
        if not (self.plat.ids and not self.sumo_drives):
            self.driver_changes((k + 1) * self.sub - 1)
            t2 = t0
        elif self.sub == 1:
            self.driver_changes(k)
            t2 = self.truth_step(k, t0)
        else:
            t2 = sub_steps(self, k, t0)
        self.sim.step()
        t3 = clock()
        self.tm.sumo_step += t3 - t2
        t_now = (k + 1) * self.dt_sumo
        self.arrivals_and_departures(t_now)
        t4 = clock()
        self.tm.bookkeeping += t4 - t3
        plat = self.plat
        if plat.ids and (self.sumo_drives or (k + 1) % self.every_sync == 0):
            self.synchronise(t_now)
        if (k + 1) % self.every_traj == 0 and plat.ids:
            chainage = self.geom.to_chainage(plat.pos)
            self.rec.trajectories(t_now, plat.ids, chainage, plat.v, plat.accel)
        if (k + 1) % self.every_det == 0:
            self.loop_period(t_now)
        self.tm.sample += clock() - t4
        if self.hooks is not None:
            self.hooks.on_step(self.sim, t_now)

    def driver_changes(self, k: int) -> None:
        """The ``[driver]`` changes due by truth step k take effect."""
        while self.changes and self.changes[0][0] <= k:
            self.kdriver = kernel_driver(self.changes.pop(0)[1])

    def truth_step(self, k: int, t0: float) -> float:
        """Full-step mode: the truth model moves the platoon, the speeds go to SUMO, the loops
        measure the move; returns the wall time at the end."""
        plat = self.plat
        v_new, idx, n_changed = self.advance(k)
        t1 = self.send_speeds(idx[:n_changed], v_new)
        plat.v = v_new
        t2 = clock()
        self.meter.step(plat.pos, v_new, self.dt)
        t2b = clock()
        self.tm.model += t1 - t0
        self.tm.set_speed += t2 - t1
        self.tm.loops += t2b - t2
        return t2b

    def send_speeds(self, idx: NDArray[np.intp], v: FloatArray) -> float:
        """Vehicles inserted since the last step come under control, then ``v[idx]`` goes to
        SUMO for the vehicles ``idx``; returns the wall time just before sending."""
        plat = self.plat
        if plat.n_fresh:
            self.sim.take_control(plat.ids[len(plat.ids) - plat.n_fresh :])
            plat.n_fresh = 0
        t1 = clock()
        self.sim.set_speeds(plat.ids, idx, v)
        self.stats.speed_commands += idx.size
        return t1

    def advance(self, k: int) -> tuple[FloatArray, NDArray[np.intp], int]:
        """The truth's step k -> k + 1 at Δt_vt (the AbV by its command, if it has one): the
        kernel moves the positions and adds the fuel in place; returns the new speeds and the
        indices of the changed ones (``idx[:n_changed]``)."""
        plat, dt = self.plat, self.dt
        n = len(plat.ids)
        v_old = plat.v
        v_new = np.empty(n)
        plat.accel = np.empty(n)
        idx = np.empty(n, dtype=np.intp)
        t_c = clock()
        abv_i, abv_cmd = self.abv_command(k, v_old)
        t_k = clock()
        n_changed, n_clip, n_neg = advance_platoon(
            plat.pos, v_old, plat.gc, self.table_lane, self.table_grade, self.kdriver, dt,
            plat.n_fresh, abv_i, abv_cmd, v_new, plat.accel, idx, plat.fuel,
        )  # fmt: skip
        self.tm.kernel += clock() - t_k
        if self.jad is not None:
            self.tm.control += t_k - t_c
        self.stats.safety_clips += n_clip
        self.stats.collisions += n_neg
        self.stats.vehicle_steps += n
        if self.jad is not None and abv_i >= 0 and k % self.every_ctrl == 0:
            v_rec = np.nan if self.abv_a is None else v_new[abv_i]
            self.jad.record(k * dt, self.x_abv, v_old[abv_i], v_rec, self.mode)
        return v_new, idx, n_changed

    def abv_command(self, k: int, v: FloatArray) -> tuple[int, float]:
        """The AbV's index (-1: no controlled AbV on the road) and its commanded acceleration
        for step k (NaN: it drives by IDM+). Every control step the controller decides, from
        the AbV's own IDM+ acceleration of this step; the command holds until the next."""
        if self.jad is None or not self.abv_on_road or self.jad.awaiting_vehicle:
            return -1, np.nan  # (awaiting: the last AbV has passed p_jen, the next not in yet)
        plat = self.plat
        assert self.abv_id is not None
        i = plat.ids.index(self.abv_id)
        if k % self.every_ctrl == 0:
            self.x_abv = float(self.geom.to_chainage(plat.pos[i]))
            a_idm = idm_step_accel(
                plat.pos, v, plat.gc, i, self.table_lane, self.table_grade, self.kdriver, self.dt
            )
            a_ctrl, self.mode = self.jad.acceleration(k * self.dt, self.x_abv, v[i], a_idm)
            self.abv_a = a_ctrl if self.mode in ("slow-in", "hold") else None
        return i, (np.nan if self.abv_a is None else self.abv_a)

    def arrivals_and_departures(self, t_now: float) -> None:
        """After SUMO's step: arrived vehicles leave the mirror, inserted ones join it."""
        sim, plat = self.sim, self.plat
        arrived = sim.arrived()
        if arrived:
            self.rec.arrivals(arrived, t_now, plat.drop_front(arrived))
            if self.abv_id in arrived:
                self.abv_on_road = False
        departed = sim.departed()
        if departed:
            pos = sim.lane_positions(departed)
            g0 = np.interp(pos, self.table_lane, self.table_grade)
            plat.append(departed, pos, sim.speeds(departed), g0)
            self.rec.departures(departed, t_now)
            if self.jad is not None and self.jad.awaiting_vehicle:
                self.abv_id = departed[0]  # trigger dispatch: the first to enter after it fired
                self.jad.assign(self.abv_id)
                self.rec.abv_ids.append(self.abv_id)
                self.sim.set_color(self.abv_id, ABV_RGBA)
            if self.abv_id in departed:
                self.abv_on_road = True
                if self.hooks is not None:
                    self.hooks.on_abv(self.sim, self.abv_id)
        self.stats.sumo_collisions += sim.colliding_count()

    def synchronise(self, t_now: float) -> None:
        """SUMO's own state: check the mirror against it (:func:`sync_errors`: above round-off
        the run fails) and re-synchronise."""
        plat, stats = self.plat, self.stats
        pos_sumo = self.sim.lane_positions(plat.ids)
        v_sumo = self.sim.speeds(plat.ids)
        sub = self.sub > 1 and not self.sumo_drives
        if not self.sumo_drives:
            err, err_v = sync_errors(plat, pos_sumo, v_sumo, t_now, sent=sub)
            stats.max_sync_error_m = max(stats.max_sync_error_m, err)
            stats.max_sync_error_mps = max(stats.max_sync_error_mps, err_v)
        if sub:  # the truth stays the sub-stepped one; SUMO's own position sets the next speeds
            plat.sumo_pos = pos_sumo
            return
        plat.pos = pos_sumo
        plat.v = v_sumo
        if self.sumo_drives:  # SUMO moved them: measure the loops on its step
            self.meter.step(plat.pos, plat.v, self.dt_sumo)

    def loop_period(self, t_now: float) -> None:
        """End of a loop period: the loops' reading through the measurement model to the
        recorder (with SUMO's own E1 readings) and the estimator, then the controller."""
        reading = self.measurement.measure(
            t_now, *self.meter.read(self.scenario.detectors.period_s)
        )
        self.rec.detectors(t_now, reading, self.sim.loop_interval(self.det_ids))
        if self.estimation is not None:
            t5 = clock()
            self.estimation.period(t_now, reading.flow_veh_h, reading.occupancy_pct)
            t6 = clock()
            self.tm.estimation += t6 - t5
            if self.jad is not None:
                x = v = None
                if self.abv_on_road:
                    i = self.plat.ids.index(str(self.abv_id))
                    x, v = float(self.geom.to_chainage(self.plat.pos[i])), float(self.plat.v[i])
                self.jad.on_period(t_now, x, v)
                self.tm.control += clock() - t6
        if self.hooks is not None:
            self.hooks.on_period(self.sim, t_now, self.estimation, self.jad)
