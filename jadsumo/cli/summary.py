"""The one-line summary ``jadsumo run`` prints: vehicles, ATT, a JAD run's outcome and ΔATT
against its no-JAD twin, collisions, and the wall time of the whole run, its twin included."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jadsumo.rundir import read_metrics

__all__ = ["recorded_wall_s", "run_summary"]


def recorded_wall_s(run_dir: Path, metrics: dict[str, Any]) -> float:
    """The wall time a finished run took, its no-JAD twin's (``run_dir/twin/``) included."""
    twin = run_dir / "twin" / "metrics.json"
    twin_s = read_metrics(twin).get("wall_s", 0.0) if twin.is_file() else 0.0
    return float(metrics["wall_s"]) + float(twin_s or 0.0)


def _jad_part(m: dict[str, Any], jad: bool) -> str:
    """``"; JAD proper, ΔATT +0.8 s/veh (twin − JAD, > 0: JAD helped)"``, or ``""`` for a
    run without the controller."""
    if not jad:
        return ""
    if "outcome" not in m:
        return "; JAD without its twin (jad.twin = false): no outcome, no ΔATT"
    d = m.get("delta_att_s")
    delta = "n/a" if d is None else f"{d:+.1f} s/veh (twin − JAD, > 0: JAD helped)"
    return f"; JAD {m['outcome']}, ΔATT {delta}"


def run_summary(out: Path, m: dict[str, Any], wall_s: float, jad: bool) -> str:
    """The line ``jadsumo run`` prints for the run at ``out`` with metrics ``m`` (``jad``: the
    controller drove the AbV)."""
    att = "n/a" if m["att_s"] is None else f"{m['att_s']:.1f} s"
    twin = " (twin included)" if (out / "twin").is_dir() else ""
    return (
        f"{out}: {m['n_vehicles']} vehicles, ATT {att}{_jad_part(m, jad)}; "
        f"collisions {m['collisions']}; wall {wall_s:.1f} s{twin}"
    )
