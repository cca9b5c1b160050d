"""Whether two run directories hold the same results: the check behind a speed change.

``uv run python tools/same_tables.py RUN_A RUN_B`` compares, in both directories and their
twins, every Parquet table exactly (values, dtypes, order), every ``metrics.json`` except the
wall times (``timings_s``, ``wall_s``) and SUMO's own outputs (``sumo/*.xml``) after their
header comment (which names the date and the temporary paths). Exit status 0 when all are equal,
1 with one line per difference otherwise. A change meant to make runs faster, not different,
runs a preset before and after it (``jadsumo run paper-proper-da --out A``) and passes this.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd


def differences(a: Path, b: Path) -> tuple[int, list[str]]:
    """The number of files compared and the ones that differ (relative paths, a reason)."""
    out: list[str] = []
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    n = 0
    for rel in files:
        pa, pb = a / rel, b / rel
        if rel.suffix not in (".parquet", ".json", ".xml") or "net" in rel.parts:
            continue
        n += 1
        if not pb.is_file():
            out.append(f"{rel}: missing in {b}")
        elif rel.suffix == ".parquet":
            if not pd.read_parquet(pa).equals(pd.read_parquet(pb)):
                out.append(f"{rel}: tables differ")
        elif rel.suffix == ".json":
            ja, jb = (json.loads(p.read_text("utf-8")) for p in (pa, pb))
            for d in (ja, jb):
                d.pop("timings_s", None)
                d.pop("wall_s", None)
            keys = sorted(k for k in ja.keys() | jb.keys() if ja.get(k) != jb.get(k))
            if keys:
                out.append(f"{rel}: {', '.join(keys)}")
        elif pa.read_text("utf-8").split("-->", 1)[-1] != pb.read_text("utf-8").split("-->", 1)[-1]:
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
