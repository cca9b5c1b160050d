"""Unknown fields: the one-line message as before, then the closest known name
(``; did you mean 'driver.T_s'?``), from --set, from a file's sections and from its top level;
nothing is suggested when nothing is close."""

from __future__ import annotations

from pathlib import Path

import pytest

from jadsumo.scenario.errors import ScenarioError, did_you_mean
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import SECTIONS, TOP_LEVEL, field_names

FILES = [
    ("[driver]\nTs = 1.3\n", "driver.Ts: unknown field; allowed in [driver]: v_des_mps", "driver.T_s"),
    ("[drivr]\nT_s = 1.3\n", "drivr: unknown field; top-level fields are name, seed, duration_s", "driver"),
    ("T_s = 1.3\n", "T_s: unknown field; top-level fields are", "driver.T_s"),
    ("durations = 60.0\n", "durations: unknown field; top-level fields are", "duration_s"),
    ("[estimation]\nmethd = 'ekf'\n", "estimation.methd: unknown field; allowed in [estimation]", "estimation.method"),
]  # fmt: skip


@pytest.mark.parametrize(("body", "start", "suggestion"), FILES, ids=[f[2] for f in FILES])
def test_a_file_with_a_typo_names_the_closest_field(
    tmp_path: Path, body: str, start: str, suggestion: str
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(body, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert message.startswith(start), message
    assert message.endswith(f"; did you mean {suggestion!r}?"), message
    assert "\n" not in message


@pytest.mark.parametrize("key", ["nosuch.x", "zzz", "driver.qqqqqq", "bogus=1"])
def test_nothing_close_suggests_nothing(key: str) -> None:
    assert did_you_mean(key.split("=")[0], field_names()) == ""
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", [key if "=" in key else f"{key}=1"])
    assert "did you mean" not in str(err.value)


def test_field_names_are_every_field_once() -> None:
    names = field_names()
    assert names[: len(TOP_LEVEL)] == list(TOP_LEVEL)
    assert len(names) == len(set(names))
    assert set(field_names("driver")) <= set(names)
    assert {n.split(".")[0] for n in names if "." in n} == set(SECTIONS)
