"""Whether two run directories hold the same results: the check behind a speed change.

``uv run python tools/same_tables.py RUN_A RUN_B`` compares, in both directories and their
twins, every Parquet table exactly (values, dtypes, order), every ``metrics.json`` except the
wall times (``timings_s``, ``wall_s``) and SUMO's own outputs (``sumo/*.xml``) after their
header comment (which names the date and the temporary paths). Exit status 0 when all are equal,
1 with one line per difference otherwise. A change meant to make runs faster, not different,
runs a preset before and after it (``jadsumo run paper-proper-da --out A``) and passes this.
RUN_A and RUN_B may be two sweep folders (``jadsumo paper --out``): every run in them is compared.

A JAD run started from its twin (``[provenance] started_from`` in either ``scenario.toml``)
differs from the run from 0 by design in SUMO's own E1 readings of the one loop period after
the start (SUMO's saved state does not hold the vehicles standing on a loop): there the
``*_sumo`` columns of ``detectors.parquet`` and that ``e1.xml`` interval are left out, and
everything else is compared as above.
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import pandas as pd

SUMO_E1 = ["flow_sumo_veh_h", "occupancy_sumo_pct", "speed_sumo_mps"]


def _start(run: Path) -> tuple[float, float] | None:
    """(the time a run started from its twin at, the end of the first loop period after it),
    or None (from 0, or no scenario.toml)."""
    try:
        doc = tomllib.loads((run / "scenario.toml").read_text("utf-8"))
    except OSError:
        return None
    start = doc.get("provenance", {}).get("started_from")
    if start is None:
        return None
    t = float(start["t_s"])
    return t, t + float(doc.get("detectors", {}).get("period_s", 60.0))


def _first_after(run_a: Path, run_b: Path) -> tuple[float, float] | None:
    """:func:`_start` of whichever of the two runs started from its twin."""
    return _start(run_a) or _start(run_b)


def _same_detectors(pa: Path, pb: Path, after: tuple[float, float] | None) -> bool:
    a, b = pd.read_parquet(pa), pd.read_parquet(pb)
    if after is None:
        return a.equals(b)
    first = a["t_s"] == after[1]
    if not first.equals(b["t_s"] == after[1]):
        return False
    return a.drop(columns=SUMO_E1).equals(b.drop(columns=SUMO_E1)) and a.loc[
        ~first, SUMO_E1
    ].equals(b.loc[~first, SUMO_E1])


def _body(path: Path, after: tuple[float, float] | None, rel: Path) -> str:
    text = path.read_text("utf-8").split("-->", 1)[-1]
    if after is None or rel.name != "e1.xml":
        return text
    skip = f'begin="{after[0]:.2f}"'
    return "\n".join(line for line in text.splitlines() if skip not in line)


def differences(a: Path, b: Path) -> tuple[int, list[str]]:
    """The number of files compared and the ones that differ (relative paths, a reason)."""
    out: list[str] = []
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    n = 0
    for rel in files:
        pa, pb = a / rel, b / rel
        if rel.suffix not in (".parquet", ".json", ".xml") or "net" in rel.parts:
            continue
        if rel.name == "runs.json":  # a sweep's log of its last call (done, skipped), not results
            continue
        n += 1
        if not pb.is_file():
            out.append(f"{rel}: missing in {b}")
        elif rel.name == "detectors.parquet":
            if not _same_detectors(pa, pb, _first_after(pa.parent, pb.parent)):
                out.append(f"{rel}: tables differ")
        elif rel.suffix == ".parquet":  # a sweep's summary has each run's wall time
            ta, tb = (pd.read_parquet(p).drop(columns="wall_s", errors="ignore") for p in (pa, pb))
            if not ta.equals(tb):
                out.append(f"{rel}: tables differ")
        elif rel.suffix == ".json":
            ja, jb = (json.loads(p.read_text("utf-8")) for p in (pa, pb))
            for d in (ja, jb):
                d.pop("timings_s", None)
                d.pop("wall_s", None)
            keys = sorted(k for k in ja.keys() | jb.keys() if ja.get(k) != jb.get(k))
            if keys:
                out.append(f"{rel}: {', '.join(keys)}")
        else:
            run_a, run_b = pa.parent.parent, pb.parent.parent  # RUN/sumo/*.xml
            after = _first_after(run_a, run_b)
            if _body(pa, after, rel) != _body(pb, after, rel):
                out.append(f"{rel}: SUMO's output differs")
    return n, out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: same_tables.py RUN_A RUN_B", file=sys.stderr)
        return 2
    n, diff = differences(Path(argv[0]), Path(argv[1]))
    for line in diff:
        print(line)
    print(f"{n} files compared, {len(diff)} differ")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
