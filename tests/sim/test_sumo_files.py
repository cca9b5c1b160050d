"""A run's ``sumo/`` folder (its twin's too) is what SUMO's own tools read: ``run.sumocfg`` loads
in the wheel's ``sumo`` with full schema validation, SUMO's ``xml2csv`` reads ``tripinfo.xml``
and ``e1.xml``, and what SUMO wrote agrees with the run's tables: tripinfo with the travel times,
the E1 file with the SUMO readings in ``detectors.parquet``, the FCD with the trajectories."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.network import (
    LaneGeometry,
    build_net,
    write_loops,
    write_routes,
    write_vtypes,
)
from jadsumo.sim.sumo import sumo_binary, sumo_home
from jadsumo.sim.sumo_files import SCHEMA_URL, SCHEMAS

pytestmark = pytest.mark.sumo

DT = 0.1  # driver.step_s = SUMO's step (full-step mode: SUMO's speeds are the truth's)
# 600 s at 1 800 veh/h (~100 vehicles leave the road), a JAD run with its twin; FCD every step
SHORT = [
    "duration_s=600", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]",
    "jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=60.0", f"output.fcd_period_s={DT}",
    f"driver.step_s={DT}", "sumo.step_s=0",
]  # fmt: skip
SUMO_FILES = ["e1.xml", "fcd.parquet", "run.sumocfg", "sumo.log", "tripinfo.xml"]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sumo-files") / "run"
    run_scenario(load_scenario("default", SHORT), out, progress=False)
    return out


def _env() -> dict[str, str]:
    return {**os.environ, "SUMO_HOME": str(sumo_home())}


def _xml2csv(xml: Path, out: Path) -> pd.DataFrame:
    """SUMO's own tools/xml/xml2csv.py from the wheel, on ``xml``."""
    tool = sumo_home() / "tools" / "xml" / "xml2csv.py"
    cmd = [sys.executable, str(tool), str(xml), "-o", str(out), "-s", ","]
    subprocess.run(cmd, check=True, capture_output=True, env=_env())
    return pd.read_csv(out)


@pytest.mark.parametrize("part", [".", "twin"])
def test_the_run_and_its_twin_have_a_sumo_folder(run: Path, part: str) -> None:
    sumo = run / part / "sumo"
    assert sorted(p.name for p in sumo.iterdir()) == SUMO_FILES
    log = (sumo / "sumo.log").read_text("utf-8")
    assert "Simulation ended at time: 600.00" in log  # SUMO's warnings are on, there were none
    assert "Warning" not in log and "Error" not in log
    loops = (run / part / "net" / "loops.add.xml").read_text("utf-8")
    assert loops.count('file="../sumo/e1.xml"') == 21  # the loops write there, not to NUL


def test_sumocfg_loads_in_sumo_with_full_schema_validation(run: Path, tmp_path: Path) -> None:
    copy = tmp_path / "run"
    subprocess.run(["cp", "-r", str(run), str(copy)], check=True)
    cfg = copy / "sumo" / "run.sumocfg"
    text = cfg.read_text("utf-8")
    assert "does NOT reproduce this run" in text and "IDM+ with the road gradient" in text
    assert "generated on" not in text  # no date: the same run gives the same bytes
    before = {p.name: p.read_bytes() for p in (copy / "sumo").iterdir()}
    valid = ["--xml-validation", "always", "--xml-validation.net", "always"]
    cmd = [sumo_binary(), "-c", str(cfg), "--end", "30", *valid, "--xml-validation.routes"]
    proc = subprocess.run([*cmd, "always"], capture_output=True, text=True, env=_env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # plain SUMO (its own IDM) wrote beside the run's files, never over them
    after = {p.name: p.read_bytes() for p in (copy / "sumo").iterdir()}
    assert {k: after[k] for k in before} == before
    assert sorted(set(after) - set(before)) == [
        f"plain-{n}" for n in SUMO_FILES if n != "run.sumocfg"
    ]
    ends = [float(i.get("end")) for i in ET.parse(copy / "sumo" / "plain-e1.xml").getroot()]
    assert ends == [30.0] * 21  # each loop's partial first period, written at --end


def test_every_xml_jadsumo_writes_names_its_schema_and_validates(tmp_path: Path) -> None:
    """Routes, loops and vehicle types under sumo's ``--xml-validation always``; the plain
    nodes and edges under netconvert's schema check (``local``: netconvert's ``always`` refuses
    even the plain files netconvert itself writes, "no declaration found for element 'nodes'")."""
    s = load_scenario("default", ["duration_s=120"])
    net = build_net(s, tmp_path)  # writes sag.nod.xml and sag.edg.xml first
    routes, _ = write_routes(s, tmp_path)
    loops = write_loops(s, LaneGeometry.from_net(net), tmp_path)
    vtypes = write_vtypes(s, tmp_path)
    files = {"sag.nod.xml": "nodes", "sag.edg.xml": "edges", "sag.rou.xml": "routes"}
    files |= {"loops.add.xml": "additional", "vtypes.add.xml": "additional"}
    for name, root in files.items():
        head = (tmp_path / name).read_text("utf-8").splitlines()[1:3]
        opening = next(line for line in head if line.startswith("<") and "!--" not in line)
        assert opening.startswith(f"<{root} ") and f"{SCHEMA_URL}{SCHEMAS[root]}" in opening
    valid = ["--xml-validation", "always", "--xml-validation.routes", "always"]
    for inputs in (["-r", str(routes), "-a", str(loops)], ["-a", str(vtypes)]):
        cmd = [sumo_binary(), "-n", str(net), *inputs, "--end", "10", *valid]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    cmd = [str(sumo_home() / "bin" / "netconvert"), "-n", "sag.nod.xml", "-e", "sag.edg.xml"]
    cmd += ["-o", "check.net.xml", "--xml-validation", "local"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_tripinfo_read_by_sumos_xml2csv_is_the_runs_travel_times(run: Path, tmp_path: Path) -> None:
    metrics = json.loads((run / "metrics.json").read_text("utf-8"))
    trips = _xml2csv(run / "sumo" / "tripinfo.xml", tmp_path / "trips.csv")
    assert len(trips) == metrics["n_vehicles"] > 90  # every vehicle that left the road
    tt = pd.read_parquet(run / "travel_times.parquet").set_index("vehicle")
    j = trips.set_index("tripinfo_id").join(tt, how="left")
    # SUMO labels a step by its begin time, jadsumo by its end: one SUMO step apart
    assert np.allclose(j.depart_s - j.tripinfo_depart, DT, atol=1e-6)
    assert np.allclose(j.arrive_s - j.tripinfo_arrival, DT, atol=1e-6)
    assert np.allclose(j.travel_time_s, j.tripinfo_duration, atol=1e-6)
    assert "abv" in j.index


def test_e1_file_is_sumos_loop_readings_in_detectors_parquet(run: Path, tmp_path: Path) -> None:
    """SUMO's E1 file against libsumo's last-interval query of the same loops (the ``*_sumo_*``
    columns): the same speeds; the same counts except a vehicle on the loop at a period's end,
    which the file books once (when it leaves) and the query in both periods, one vehicle more;
    the occupancies differ by at most that vehicle's time on the loop, L/v over the period."""
    e1 = _xml2csv(run / "sumo" / "e1.xml", tmp_path / "e1.csv")
    det = pd.read_parquet(run / "detectors.parquet")
    m = det.merge(e1, left_on=["t_s", "detector"], right_on=["interval_end", "interval_id"])
    assert len(m) == len(det) == len(e1) == 21 * 10  # 21 loops, ten 60-s periods
    assert (m.interval_end - m.interval_begin == 60.0).all()
    speed = m.interval_speed.where(m.interval_speed >= 0)  # SUMO's -1 = no vehicle = NaN
    assert np.allclose(speed, m.speed_sumo_mps, atol=0.005, equal_nan=True)  # %.2f
    extra = m.flow_sumo_veh_h / 60.0 - m.interval_nVehContrib  # veh/h over 60 s -> vehicles
    assert set(extra) <= {0.0, 1.0} and (extra == 0.0).mean() > 0.97
    one_vehicle_pct = 100.0 * 4.0 / (m.speed_sumo_mps.fillna(27.0) * 60.0)  # L = 4 m
    assert ((m.interval_occupancy - m.occupancy_sumo_pct).abs() <= one_vehicle_pct + 0.005).all()
    assert m.interval_nVehContrib.sum() > 1000  # the loops did count traffic


def test_fcd_is_the_truths_trajectories(run: Path) -> None:
    """SUMO's FCD (Parquet) at SUMO time t is the state jadsumo records at t + Δt: the same
    positions (chainage = SUMO's x) to double round-off, speeds to float32 round-off."""
    fcd = pd.read_parquet(run / "sumo" / "fcd.parquet").dropna(subset=["vehicle_id"])
    fcd["t_s"] = np.round(fcd["timestep_time"] + DT, 6)
    traj = pd.read_parquet(run / "trajectories.parquet")
    m = traj.merge(fcd, left_on=["t_s", "vehicle"], right_on=["t_s", "vehicle_id"], how="left")
    assert m["vehicle_x"].notna().all() and len(m) > 50_000  # every sample has its FCD row
    assert (m.vehicle_x - m.pos_m).abs().max() < 1e-9
    assert ((m.vehicle_speed - m.speed_mps).abs() <= 1e-6 * m.speed_mps.clip(lower=1.0)).all()
    assert m.speed_mps.min() < 25.0  # not a trivial free flow: vehicles slowed on the upgrade
