"""A third-party controller for jadsumo: the JAD controller's predictions, but the AbV is never
slowed in (it drives by IDM+ throughout), a baseline for a controller study.

Use it with ``jad.controller = "tests.plugins.idm_controller:IDMOnly"``.
"""

from __future__ import annotations

from jadsumo.control.controller import JADController
from jadsumo.control.law import Mode


class IDMOnly(JADController):
    def acceleration(
        self, t_s: float, pos_m: float, v_mps: float, a_des: float
    ) -> tuple[float, Mode]:
        """IDM+'s own acceleration; mode "free" leaves the AbV to the truth's IDM+."""
        return a_des, "free"
