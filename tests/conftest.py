"""Test session set-up: single-threaded BLAS, as the ``jadsumo`` command sets for itself
(:mod:`jadsumo.cli.entry`), before anything imports numpy; and the short JAD run that several
test modules read."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

JAD = ["jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=900.0", "driver.step_s=0.1",
       "sumo.step_s=0"]  # fmt: skip


@pytest.fixture(scope="session")
def jad_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Closed-loop JAD on the ci-breakdown truth (full-step at 0.1 s), with its twin in
    ``twin/``."""
    from jadsumo.experiments.run import run_scenario
    from jadsumo.scenario.loading import load_scenario

    out = tmp_path_factory.mktemp("jad") / "run"
    run_scenario(load_scenario("ci-breakdown", JAD), out, progress=False)
    return out
