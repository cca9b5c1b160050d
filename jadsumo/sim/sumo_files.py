"""SUMO's own files of a run: the schema header of every XML file jadsumo writes, SUMO's outputs
(tripinfo, the E1 loops' own file, the log, FCD) and the run's ``run.sumocfg``.

Every run directory (and its ``twin/``) holds a ``sumo/`` folder that SUMO's tools read:

- ``tripinfo.xml`` (``--tripinfo-output``), ``e1.xml`` (the loops' ``file=``), ``sumo.log``
  (``--log``: SUMO's messages, warnings and errors) and, when ``output.fcd_period_s`` > 0,
  ``fcd.parquet`` (``--fcd-output`` every ``--device.fcd.period``; SUMO writes Parquet for a
  file name ending in ``.parquet``, since 1.24);
- ``run.sumocfg``, written by SUMO itself (``--save-configuration``, paths relative to it) from
  the very command the run used, plus ``--output-prefix plain-``: plain SUMO started on it runs
  SUMO's own car-following model (the vType's IDM), not the IDM+ truth jadsumo imposed, so its
  outputs go to ``plain-*`` files beside the run's and never overwrite them. A comment in the
  file says so.

The XML header is the one ``sumolib.xml.writeHeader`` writes (the root element naming its schema
at ``http://sumo.dlr.de/xsd/``, which SUMO resolves to the wheel's ``data/xsd``), without its
date, so that regenerated files stay byte-identical; with it SUMO's ``--xml-validation always``
passes.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from jadsumo.sim.sumo import sumo_binary, sumo_home

SCHEMA_URL = "http://sumo.dlr.de/xsd/"
#: the schema of each root element jadsumo writes
SCHEMAS = {
    "nodes": "nodes_file.xsd",
    "edges": "edges_file.xsd",
    "additional": "additional_file.xsd",
    "routes": "routes_file.xsd",
}
SUMO_DIR = "sumo"
SUMOCFG = "run.sumocfg"
TRIPINFO = "tripinfo.xml"
E1_FILE = "e1.xml"
LOG = "sumo.log"
FCD = "fcd.parquet"
#: the prefix ``run.sumocfg`` gives every output of plain SUMO (``--output-prefix``)
PLAIN_PREFIX = "plain-"

SUMOCFG_NOTE = """\
<!-- jadsumo run {name!r}: the network, routes and loops of this run, with the SUMO options it
     ran with (paths relative to this file).

     Plain SUMO on these files (sumo -c run.sumocfg, or sumo-gui) runs SUMO's own built-in
     car-following model, the vType's IDM; it does NOT reproduce this run. jadsumo's truth is
     IDM+ with the road gradient and gradient compensation, computed in Python and imposed on
     every vehicle each step through libsumo (setSpeed, speed mode 32). To see the truth:
     `jadsumo replay RUN_DIR` (sumo-gui, exactly this run), the run's trajectories.parquet, or
     SUMO's FCD of the run (fcd.parquet, when output.fcd_period_s > 0).

     output-prefix "{prefix}" sends plain SUMO's outputs to {prefix}tripinfo.xml, {prefix}e1.xml,
     {prefix}sumo.log, ... so the run's own tripinfo.xml, e1.xml and sumo.log are never
     overwritten. -->
"""


def xml_open(root: str, comment: str = "") -> str:
    """The XML declaration, an optional comment and ``root``'s opening tag naming its schema."""
    note = f"<!-- {comment} -->\n" if comment else ""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f"{note}"
        f'<{root} xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        f'xsi:noNamespaceSchemaLocation="{SCHEMA_URL}{SCHEMAS[root]}">\n'
    )


@dataclass(frozen=True)
class SumoOutputs:
    """Where SUMO writes its own outputs of one run: ``folder`` (``RUN/sumo``)."""

    folder: Path
    fcd_period_s: float = 0.0  # 0 = no FCD

    @property
    def tripinfo(self) -> Path:
        return self.folder / TRIPINFO

    @property
    def e1(self) -> Path:
        return self.folder / E1_FILE

    @property
    def log(self) -> Path:
        return self.folder / LOG

    @property
    def fcd(self) -> Path | None:
        return self.folder / FCD if self.fcd_period_s > 0 else None

    @property
    def sumocfg(self) -> Path:
        return self.folder / SUMOCFG

    def loop_file(self, loops_dir: Path) -> str:
        """The loops' ``file=`` (relative to the additional file's folder, as SUMO reads it)."""
        return os.path.relpath(self.e1, loops_dir)

    def options(self) -> list[str]:
        """SUMO's output options of the run (the loops' file is in the additional file)."""
        opts = ["--tripinfo-output", str(self.tripinfo), "--log", str(self.log)]
        if self.fcd is not None:
            opts += ["--fcd-output", str(self.fcd), "--device.fcd.period", f"{self.fcd_period_s:g}"]
        return opts


def write_sumocfg(command: list[str], cfg: Path, name: str) -> Path:
    """``cfg`` as SUMO saves the configuration of ``command`` (paths relative to ``cfg``), with
    ``--output-prefix plain-`` and the note that plain SUMO is not the truth. SUMO's date stamp
    is dropped, so the same run gives the same bytes."""
    cmd = [
        sumo_binary(),
        *command[1:],
        "--output-prefix",
        PLAIN_PREFIX,
        "--save-configuration",
        str(cfg),
        "--save-configuration.relative",
        "true",
    ]
    env = {**os.environ, "SUMO_HOME": str(sumo_home())}
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    if proc.returncode != 0 or not cfg.is_file():
        raise RuntimeError(f"sumo --save-configuration failed ({proc.returncode}): {proc.stderr}")
    text = re.sub(r"generated on \S+ by", "generated by", cfg.read_text("utf-8"), count=1)
    head, sep, body = text.partition("<sumoConfiguration")
    note = SUMOCFG_NOTE.format(name=name, prefix=PLAIN_PREFIX)
    cfg.write_text(head + note + "\n" + sep + body, encoding="utf-8")
    return cfg
