"""The platoon mirror: the vehicles on the lane, front to back, kept in arrays beside SUMO,
and the check that SUMO's own state still equals it (to round-off, or the run fails).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jadsumo.numeric import FloatArray


@dataclass
class Platoon:
    """Vehicles on the lane, front (index 0) to back, mirrored from SUMO."""

    ids: list[str] = field(default_factory=list)
    pos: FloatArray = field(default_factory=lambda: np.empty(0))  # lane position of the front
    v: FloatArray = field(default_factory=lambda: np.empty(0))
    gc: FloatArray = field(default_factory=lambda: np.empty(0))  # compensated gradient (eq. 6)
    accel: FloatArray = field(default_factory=lambda: np.empty(0))  # over the last step
    fuel: FloatArray = field(default_factory=lambda: np.empty(0))  # VT-Micro so far [ml]
    n_fresh: int = 0  # vehicles at the back not yet under external control
    # sub-stepped mode only (SUMO's step > the truth's): SUMO's own position and the speed it
    # was last sent, which differ from the truth's pos and v between and at SUMO steps
    sumo_pos: FloatArray = field(default_factory=lambda: np.empty(0))
    v_sumo: FloatArray = field(default_factory=lambda: np.empty(0))

    def drop_front(self, arrived: tuple[str, ...]) -> dict[str, float]:
        """Remove the arrived vehicles; returns their accumulated fuel [ml]."""
        gone = set(arrived)  # on one lane always the front vehicles; not assumed here
        m = len(gone)
        if set(self.ids[:m]) == gone:  # the front m: slices, the same result as the masks
            fuel = {v: float(f) for v, f in zip(self.ids[:m], self.fuel[:m].tolist(), strict=True)}
            del self.ids[:m]
            self.pos, self.v, self.gc, self.accel, self.fuel, self.sumo_pos, self.v_sumo = (
                a[m:].copy()
                for a in (self.pos, self.v, self.gc, self.accel, self.fuel, self.sumo_pos,
                          self.v_sumo)
            )  # fmt: skip
            self.n_fresh = min(self.n_fresh, len(self.ids))
            return fuel
        keep = np.array([i not in gone for i in self.ids])
        fuel = {v: float(f) for v, f, kp in zip(self.ids, self.fuel, keep, strict=True) if not kp}
        self.ids = [i for i in self.ids if i not in gone]
        self.pos, self.v, self.gc, self.accel, self.fuel, self.sumo_pos, self.v_sumo = (
            a[keep]
            for a in (self.pos, self.v, self.gc, self.accel, self.fuel, self.sumo_pos, self.v_sumo)
        )
        self.n_fresh = min(self.n_fresh, len(self.ids))
        return fuel

    def append(self, ids: tuple[str, ...], pos: FloatArray, v: FloatArray, gc: FloatArray) -> None:
        order = np.argsort(-pos, kind="stable")  # several in one step: front first
        self.ids.extend(ids[i] for i in order)
        self.pos = np.concatenate((self.pos, pos[order]))
        self.v = np.concatenate((self.v, v[order]))
        self.gc = np.concatenate((self.gc, gc[order]))
        self.accel = np.concatenate((self.accel, np.zeros(len(ids))))
        self.fuel = np.concatenate((self.fuel, np.zeros(len(ids))))
        self.sumo_pos = np.concatenate((self.sumo_pos, pos[order]))
        self.v_sumo = np.concatenate((self.v_sumo, v[order]))
        self.n_fresh += len(ids)


SYNC_TOLERANCE_M = 1e-6
"""How far [m] SUMO's position of a vehicle may be from the truth's before the run fails. The
mirror is SUMO's state bit for bit in every run so far (0.0); 1e-6 m leaves room for round-off
only: anything larger means SUMO did not apply an imposed speed as the truth computed it."""
SYNC_TOLERANCE_MPS = 1e-6
"""The same for speeds [m/s]."""


class SyncError(RuntimeError):
    """SUMO's state left the truth (the run fails: exit status 1, no run directory)."""


def sync_errors(
    plat: Platoon, pos_sumo: FloatArray, v_sumo: FloatArray, t_s: float, *, sent: bool = False
) -> tuple[float, float]:
    """The largest |position| [m] and |speed| [m/s] differences between SUMO's state and the
    mirror; raises :class:`SyncError` naming the vehicle and the time when either is above
    :data:`SYNC_TOLERANCE_M` / :data:`SYNC_TOLERANCE_MPS`. SUMO's positions are compared with
    the truth's (``plat.pos``); its speeds with the truth's (``plat.v``), or with ``sent``, the
    speeds it was sent (``plat.v_sumo``: sub-stepped, SUMO moves at the step's mean speed)."""
    dp = np.abs(pos_sumo - plat.pos)
    dv = np.abs(v_sumo - (plat.v_sumo if sent else plat.v))
    for diff, tol, what, unit in ((dp, SYNC_TOLERANCE_M, "position", "m"),
                                  (dv, SYNC_TOLERANCE_MPS, "speed", "m/s")):  # fmt: skip
        over = np.flatnonzero(~(diff <= tol))  # NaN counts as over
        if over.size:
            i = int(over[np.argmax(np.where(np.isfinite(diff[over]), diff[over], np.inf))])
            raise SyncError(
                f"SUMO's state left the truth at t = {t_s:g} s: vehicle {plat.ids[i]}'s {what} "
                f"differs by {diff[i]:.3g} {unit} (tolerance {tol:g} {unit}); SUMO did not "
                "apply the imposed speeds as computed"
            )
    return (float(dp.max()) if dp.size else 0.0), (float(dv.max()) if dv.size else 0.0)
