"""A road from a file, wrong: one line naming the field and what is wrong, exit status 2, and
nothing written. The networks are built by netconvert from plain nodes with z; the scenario
file names them relative to its own folder."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from tests.cli.test_cli_errors import assert_refused
from tests.scenario.roads import write_net

pytestmark = pytest.mark.sumo

SCENARIO = """\
[road]
net_file = "net/test.net.xml"
route_edges = ["e1", "e2", "e3"]
length_m = 1500.0

[jad]
p_jen_m = 1000.0
p_ep_m = 1300.0
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("road-files")
    pts = [(0.0, 0.0), (1000.0, -5.0), (1300.0, -4.25), (2000.0, 16.75), (2500.0, 31.75)]
    nodes = [(f"n{i}", p, 0.0, z) for i, (p, z) in enumerate(pts)]
    nodes += [("f0", 0.0, 500.0, 0.0), ("f1", 500.0, 500.0, 0.0)]
    edges = [(f"e{i}", f"n{i - 1}", f"n{i}", 1) for i in range(1, 4)]
    edges += [("wide", "n3", "n4", 2), ("away", "f0", "f1", 1)]
    (root / "net").mkdir()
    write_net(root / "net", nodes, edges)
    (root / "flat").mkdir()
    write_net(root / "flat", [("a", 0.0, 0.0, 0.0), ("b", 2000.0, 0.0, 0.0)], [("e1", "a", "b", 1)])
    (root / "road.toml").write_text(SCENARIO, encoding="utf-8")
    (root / "straight.csv").write_text("chainage_m,elevation_m\n0,0\n3000,-15\n", encoding="utf-8")
    (root / "badrow.csv").write_text("chainage_m,elevation_m\n0,0\n100;1\n", encoding="utf-8")
    (root / "noheader.csv").write_text("0,0\n3000,-15\n", encoding="utf-8")
    (root / "steep.csv").write_text("chainage_m,elevation_m\n0,0\n100,12\n", encoding="utf-8")
    return root


def _set(*overrides: str) -> list[str]:
    return ["run", "road.toml", *(a for o in overrides for a in ("--set", o))]


BAD = [
    (_set("road.route_edges=['e1', 'e9']"),
     "road.route_edges = ['e1', 'e9']: edge 'e9' is not in test.net.xml"),
    (_set("road.route_edges=['e3', 'wide']"),
     "road.route_edges = ['e3', 'wide']: edge 'wide' has 2 lanes; the road is one lane"),
    (_set("road.route_edges=['e1', 'e3']"),
     "road.route_edges = ['e1', 'e3']: edge 'e3' does not follow 'e1': no connection"),
    (_set("road.route_edges=['e1', 'away']"), "edge 'away' does not follow 'e1'"),
    (_set("road.route_edges=[]"), "road.route_edges = []: must name the route's edges"),
    (_set("road.net_file='flat/test.net.xml'", "road.route_edges=['e1']"),
     "test.net.xml': has no elevation along road.route_edges (every z is 0)"),
    (_set("road.length_m=5000"),
     "road.length_m = 5000.0: must be at most the length of the road in road.net_file (1996.0 m)"),
    (_set("road.net_file='nope.net.xml'"), "road.net_file = '"),
    (_set("road.grade_up=0.02"),
     "road.grade_up = 0.02: must be left out with road.net_file"),
    (_set("road.profile_file='straight.csv'"), "road.profile_file is set too; give one of them"),
    (["run", "--set", "road.route_edges=['e1']"],
     "road.route_edges = ['e1']: needs road.net_file"),
    (["run", "--set", "road.profile_file='straight.csv'", "--set", "road.length_m=3000"],
     "straight.csv': has no sag in its first road.length_m = 3000 m"),
    (["run", "--set", "road.profile_file='badrow.csv'"],
     "badrow.csv': line 3: expected two numbers chainage_m,elevation_m, got '100;1'"),
    (["run", "--set", "road.profile_file='noheader.csv'"],
     "must start with the header row chainage_m,elevation_m"),
    (["run", "--set", "road.profile_file='steep.csv'"],
     "the piece 0-100 m has a gradient of +12.00 %; it must be in [-10 %, +10 %]"),
    (["run", "--set", "road.profile_file='nope.csv'"], "no such file: must name a CSV"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a[1:]) for a, _ in BAD])
def test_a_wrong_road_file_is_one_line_exit_2_and_nothing_written(
    argv: list[str],
    message: str,
    files: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(files)
    assert_refused(argv, message, files, capsys)


def test_the_route_is_read_relative_to_the_scenario_file(
    files: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)  # elsewhere: the file's own folder is what counts
    assert main(["show", str(files / "road.toml")]) == 0
    out = capsys.readouterr().out
    assert f'net_file = "{files / "net" / "test.net.xml"}"' in out


def test_the_command_exits_with_status_2(files: Path) -> None:
    """The console command itself, as a user runs it."""
    cmd = [sys.executable, "-m", "jadsumo.cli", "show", "road.toml", "--set",
           "road.route_edges=['e1', 'e9']"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=files, capture_output=True, text=True, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().endswith("edge 'e9' is not in test.net.xml")
