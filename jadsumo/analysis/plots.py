"""Figures of a run. Every function takes tables (not files) and returns a matplotlib Figure;
the caller saves it. Nothing here reads files or touches the global pyplot state."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from jadsumo.analysis.outcome import vehicle_crossing
from jadsumo.analysis.travel import abv_vehicles
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.truth.profile import sags

SPEED_CMAP = "cividis"  # speeds: perceptually uniform and colour-blind safe (dark = slow)
DENSITY_CMAP = "viridis"  # densities: perceptually uniform (bright = dense)
#: the colour maps' resolution (matplotlib's default lookup table): speeds within one of this
#: many bands of the colour scale are drawn in one colour
COLOUR_LEVELS = 256


def time_space_diagram(
    traj: pd.DataFrame,
    scenario: Scenario,
    loop_pos_m: np.ndarray | None = None,
    *,
    ax: Axes | None = None,
    every_nth_vehicle: int = 1,
    v_max: float | None = None,
    predictions: pd.DataFrame | None = None,
    twin_traj: pd.DataFrame | None = None,
) -> Figure:
    """Trajectories in the time-space plane coloured by speed [m/s] (paper Fig. 5 style).

    The sags (:func:`jadsumo.truth.profile.sags`) are shaded and the loops drawn as thin
    horizontal lines. Positions are shown in km, time in minutes.

    Args:
        traj: the ``trajectories.parquet`` table.
        scenario: the run's scenario (for the sag and the road length).
        loop_pos_m: loop chainages [m] to mark; None to leave them out.
        ax: draw into this Axes instead of a new figure.
        every_nth_vehicle: thin out the vehicles for very dense runs.
        v_max: top of the colour scale [m/s] (default: the driver's v_des).
        predictions: ``predictions.parquet`` of a JAD run: the carried shadow positions and
            the predicted absorbing end points (t_ep at p_ep) are drawn.
        twin_traj: the no-JAD twin's trajectories: its (uncontrolled) AbV is drawn dashed.
    """
    if ax is None:
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.get_figure()  # type: ignore[assignment]
    road = scenario.road
    v_top = scenario.driver.v_des_mps if v_max is None else v_max
    if not traj.empty:
        _draw_speed_segments(fig, ax, traj, every_nth_vehicle, Normalize(vmin=0.0, vmax=v_top))
    _draw_sag_and_loops(ax, scenario, loop_pos_m)
    _draw_driver_changes(ax, scenario)
    abvs = abv_vehicles(traj) if "is_abv" in traj else []
    _draw_abvs(ax, traj, abvs, "-", "AbV")
    if twin_traj is not None:  # the same vehicles uncontrolled
        _draw_abvs(ax, twin_traj, abvs, "--", "AbV without JAD (twin)")
    if predictions is not None and not predictions.empty:
        _draw_predictions(ax, predictions, scenario.jad.p_ep_m)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xlim(0, scenario.duration_s / 60)
    ax.set_ylim(0, road.length_m / 1000)
    ax.set_xlabel("time [min]")
    ax.set_ylabel("position [km]")
    ax.set_title(f"{scenario.name}: time-space diagram (loops as thin lines, sag shaded)")
    return fig


def _draw_abvs(ax: Axes, traj: pd.DataFrame, vehicles: list[str], style: str, label: str) -> None:
    """Each AbV's track (numbered from 1 in the order dispatched), one legend entry."""
    for k, vid in enumerate(vehicles, start=1):
        a = traj[traj["vehicle"] == vid].sort_values("t_s")
        if a.empty:
            continue
        ax.plot(a.t_s / 60, a.pos_m / 1000, style, color="magenta", lw=1.8,
                label=label if k == 1 else None, gid=f"abv-{k}")  # fmt: skip
        if len(vehicles) > 1:
            start = (a.t_s.iloc[0] / 60, 0.0)
            ax.annotate(str(k), start, xytext=(0, 3), textcoords="offset points",
                        color="magenta", fontsize=8, ha="center")  # fmt: skip


def jad_and_twin(
    traj: pd.DataFrame,
    twin_traj: pd.DataFrame,
    scenario: Scenario,
    predictions: pd.DataFrame | None = None,
    *,
    every_nth_vehicle: int = 1,
) -> Figure:
    """The JAD run beside its no-JAD twin (paper Fig. 5 style, shared axes): every AbV in both
    (in the twin, the same vehicles uncontrolled), the predicted end points on the JAD side,
    the true ones (where each twin AbV reaches p_ep) on the twin's, so the absorption shows as
    the jam missing on the right that is there on the left."""
    fig = Figure(figsize=(15, 5.5), layout="constrained")
    ax_n, ax_j = fig.subplots(1, 2, sharex=True, sharey=True)
    norm = Normalize(vmin=0.0, vmax=scenario.driver.v_des_mps)
    abvs = abv_vehicles(traj)
    for ax, tdf, style, title in (
        (ax_n, twin_traj, "--", "no JAD (twin): the same vehicles uncontrolled"),
        (ax_j, traj, "-", "JAD"),
    ):
        if not tdf.empty:
            _draw_speed_segments(fig, ax, tdf, every_nth_vehicle, norm, colorbar=ax is ax_j)
        _draw_sag_and_loops(ax, scenario, None)
        _draw_abvs(ax, tdf, abvs, style, "AbV" if ax is ax_j else "AbV uncontrolled")
        ax.axhline(scenario.jad.p_ep_m / 1000, color="magenta", lw=0.6, ls=":")
        ax.set_title(f"{scenario.name}: {title}", fontsize=10)
        ax.set_xlabel("time [min]")
    p_ep = scenario.jad.p_ep_m
    ends = [vehicle_crossing(twin_traj, vid, p_ep) for vid in abvs]
    t_true = [t for t in ends if t is not None]
    ax_n.plot(np.asarray(t_true) / 60, np.full(len(t_true), p_ep / 1000), "o", mfc="none",
              color="k", ms=7, label="true end point (twin AbV at p_ep)")  # fmt: skip
    if predictions is not None and not predictions.empty:
        _draw_predictions(ax_j, predictions, p_ep)
    for ax in (ax_n, ax_j):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
    ax_n.set_xlim(0, scenario.duration_s / 60)
    ax_n.set_ylim(0, scenario.road.length_m / 1000)
    ax_n.set_ylabel("position [km]")
    return fig


def _draw_speed_segments(
    fig: Figure,
    ax: Axes,
    traj: pd.DataFrame,
    every_nth_vehicle: int,
    norm: Normalize,
    colorbar: bool = True,
) -> None:
    """Every vehicle's track as line segments coloured by speed, with a colour bar."""
    df = traj.sort_values(["vehicle", "t_s"], kind="stable")
    keep_ids = pd.unique(df["vehicle"].to_numpy())[::every_nth_vehicle]
    df = df[df["vehicle"].isin(keep_ids)]
    segs, v_seg = speed_segments(
        df["t_s"].to_numpy() / 60.0,
        df["pos_m"].to_numpy() / 1000.0,
        df["speed_mps"].to_numpy(),
        df["vehicle"].to_numpy(),
        norm,
    )
    # an (n, 2, 2) array, what LineCollection takes fastest (its stubs say a sequence)
    lc = LineCollection(segs, cmap=SPEED_CMAP, norm=norm, linewidths=0.4)  # type: ignore[arg-type]
    lc.set_array(v_seg)
    ax.add_collection(lc)
    if colorbar:
        cb = fig.colorbar(lc, ax=ax, pad=0.01)
        cb.set_label("speed [m/s]")


def speed_segments(
    t: FloatArray,
    x: FloatArray,
    v: FloatArray,
    vehicle: np.ndarray,
    norm: Normalize,
    levels: int = COLOUR_LEVELS,
    max_samples: int = 60,
) -> tuple[FloatArray, FloatArray]:
    """The line segments of the tracks (samples sorted by vehicle, then time) and their speeds.

    A segment joins two consecutive samples of one vehicle; its speed is the mean of its ends.
    Consecutive segments of one vehicle whose speeds fall in the same of ``levels`` equal bins
    of ``norm``'s range (a colour map's own resolution: the same colour) are drawn as one,
    joining the first sample to the last, at most ``max_samples`` samples long: a vehicle in
    free flow is a handful of segments instead of one per sample. Within a bin the speed varies
    by at most (v_max - v_min)/``levels``, so the joined segment leaves the track by at most
    that times its duration (0.1 m/s x 60 s = 6 m, below a pixel of a 10-km axis).

    Returns ``(segments, speeds)``: an (n, 2, 2) array of ((t0, x0), (t1, x1)) and the mean
    speed of the samples' segments each stands for.
    """
    same = vehicle[1:] == vehicle[:-1]
    v_mid = (v[:-1] + v[1:]) / 2
    lo, hi = float(norm.vmin), float(norm.vmax)  # type: ignore[arg-type]
    band = np.clip(np.floor((v_mid - lo) / max(hi - lo, 1e-12) * levels), -1, levels)
    # a new run of segments starts at every segment whose predecessor is not its own vehicle's
    # or lies in another band, and after every max_samples segments of one run
    start = np.ones(len(v_mid), dtype=bool)
    start[1:] = ~(same[1:] & same[:-1] & (band[1:] == band[:-1]))
    start[~same] = True  # segments across two vehicles are dropped below
    run_id = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    pos_in_run = np.arange(len(v_mid)) - first[run_id]
    start |= pos_in_run % max_samples == 0
    run_id = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    last = np.r_[first[1:], len(v_mid)] - 1  # the run's last segment
    valid = same[first]  # a run is one vehicle's, or the lone segment across two
    sums = np.bincount(run_id[same], weights=v_mid[same], minlength=len(first))
    counts = np.bincount(run_id[same], minlength=len(first))
    pts = np.stack([t, x], axis=1)
    segs = np.stack([pts[first], pts[last + 1]], axis=1)[valid]
    return segs, (sums / np.maximum(counts, 1))[valid]


def _draw_sag_and_loops(ax: Axes, scenario: Scenario, loop_pos_m: np.ndarray | None) -> None:
    """The sags shaded and labelled; the loops (if given) as thin horizontal lines."""
    for begin_m, end_m in sags(scenario.road):
        ax.axhspan(begin_m / 1000, end_m / 1000, color="0.5", alpha=0.25, lw=0)
        ax.text(
            0.005,
            (begin_m + end_m) / 2000,
            " sag",
            transform=ax.get_yaxis_transform(),
            va="center",
            fontsize=8,
        )
    if loop_pos_m is not None:
        for p in np.asarray(loop_pos_m, dtype=float):
            ax.axhline(p / 1000, color="k", lw=0.3, alpha=0.5)


def _draw_driver_changes(ax: Axes, scenario: Scenario) -> None:
    """Traffic characteristics changing mid-run (e.g. rain): a dashed line, labelled."""
    d = scenario.driver
    T_old, v_old = d.T_s, d.v_des_mps
    for t_c, T_new, v_new in zip(d.change_at_s, d.T_after_s, d.v_des_after_mps, strict=True):
        ax.axvline(t_c / 60, color="k", lw=0.8, ls="--")
        ax.text(
            t_c / 60,
            0.99,
            f"T {T_old:g}→{T_new:g} s, v_des {v_old:g}→{v_new:g} m/s ",
            transform=ax.get_xaxis_transform(),
            rotation=90,
            ha="right",
            va="top",
            fontsize=7,
            bbox={"facecolor": "white", "alpha": 0.8, "lw": 0, "pad": 1},
        )
        T_old, v_old = T_new, v_new


def _draw_predictions(ax: Axes, predictions: pd.DataFrame, p_ep_m: float) -> None:
    """A JAD run's carried shadow positions and predicted absorbing end points (t_ep at p_ep)."""
    ax.plot(
        predictions.t_s / 60,
        predictions.shadow_pos_m / 1000,
        ".",
        color="k",
        ms=4,
        label="shadow (carried)",
    )
    ok = predictions.t_ep_s.notna()
    ax.plot(
        predictions.t_ep_s[ok] / 60,
        np.full(int(ok.sum()), p_ep_m / 1000),
        "x",
        color="k",
        ms=6,
        label="predicted end point (t_ep, p_ep)",
    )
    ax.axhline(p_ep_m / 1000, color="magenta", lw=0.6, ls=":")


def loop_speed_heatmap(detectors: pd.DataFrame, scenario: Scenario) -> Figure:
    """60-s loop mean speed [m/s] over time and position (what the estimator sees)."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.add_subplot()
    table = detectors.pivot(index="pos_m", columns="t_s", values="speed_mps")
    t = table.columns.to_numpy() / 60.0
    x = table.index.to_numpy() / 1000.0
    mesh = ax.pcolormesh(
        t,
        x,
        table.to_numpy(),
        shading="nearest",
        cmap=SPEED_CMAP,
        vmin=0,
        vmax=scenario.driver.v_des_mps,
    )
    fig.colorbar(mesh, ax=ax, pad=0.01).set_label("loop speed [m/s]")
    ax.set_xlabel("time [min] (end of period)")
    ax.set_ylabel("loop position [km]")
    ax.set_title(f"{scenario.name}: loop speeds")
    return fig


def density_comparison(estimates: pd.DataFrame, scenario: Scenario) -> Figure:
    """Estimated vs trajectory-derived cell densities [veh/km], time-space heat maps side by
    side (same colour scale)."""
    fig = Figure(figsize=(12, 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    vmax = max(
        float(np.nanmax(estimates["density_veh_km"])),
        float(np.nanmax(estimates["true_density_veh_km"]))
        if estimates["true_density_veh_km"].notna().any()
        else 0.0,
    )
    mesh = None
    for ax, col, title in zip(
        axes,
        ("density_veh_km", "true_density_veh_km"),
        (f"estimated ({scenario.estimation.method})", "truth (trajectories)"),
        strict=True,
    ):
        table = estimates.pivot(index="cell", columns="t_s", values=col)
        t = table.columns.to_numpy() / 60.0
        x = (
            estimates.groupby("cell")["x_from_m"].first().to_numpy() + scenario.ctm.cell_m / 2
        ) / 1000
        mesh = ax.pcolormesh(
            t, x, table.to_numpy(), shading="nearest", cmap=DENSITY_CMAP, vmin=0, vmax=vmax
        )
        for sag_m in sags(scenario.road):
            for at_m in sag_m:
                ax.axhline(at_m / 1000, color="w", lw=0.6, ls="--")
        ax.set_title(title)
        ax.set_xlabel("time [min]")
    axes[0].set_ylabel("position [km]")
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, pad=0.01).set_label("density [veh/km]")
    fig.suptitle(f"{scenario.name}: cell densities at the analysis times (sag dashed)")
    return fig


def parameter_estimates(
    params: pd.DataFrame, scenario: Scenario, truth: dict[str, float] | None = None
) -> Figure:
    """The three FD parameter estimates over time with ±2 sd bands; the values the loops show
    (``truth``, e.g. metrics' ``fd_true``) as dashed lines."""
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    labels = {
        "v_fr_mps": "v_fr [m/s]",
        "rho_cr_nor_veh_km": "ρ_cr,nor [veh/km]",
        "rho_cr_sag_veh_km": "ρ_cr,sag [veh/km]",
    }
    t = params["t_s"].to_numpy() / 60.0
    for ax, (col, label) in zip(axes, labels.items(), strict=True):
        mean = params[col].to_numpy()
        sd = params[f"{col}_sd"].to_numpy()
        ax.plot(t, mean, color="C0", lw=1.2, label="estimate")
        if np.isfinite(sd).any():
            ax.fill_between(
                t, mean - 2 * sd, mean + 2 * sd, color="C0", alpha=0.2, lw=0, label="±2 sd"
            )
        if truth is not None and truth.get(col) is not None:
            ax.axhline(float(truth[col]), color="k", ls="--", lw=0.8, label="as the loops show")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [min]")
    fig.suptitle(f"{scenario.name}: FD parameter estimates ({scenario.estimation.method})")
    return fig
