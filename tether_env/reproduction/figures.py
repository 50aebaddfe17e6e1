"""The figures of the paper's reproduction (:mod:`tether_env.reproduction.report`): Fig. 3 to 13.

Each function draws one figure (or, :func:`fig_loci`, the five root loci) on a
:class:`matplotlib.figure.Figure`, never through pyplot's global state, and saves it as a PNG.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from tether_env.analysis.equilibrium import Branch, Equilibrium
from tether_env.analysis.lqr import ClosedLoopRun
from tether_env.analysis.timing import RECOVERY_S
from tether_env.physics.state import THETA_P, THETA_T, R
from tether_env.physics.termination import ALTITUDE_ERROR, FLIPPED_PROBE, NON_FINITE, REASONS, SLACK_TETHER
from tether_env.physics.thrust import ThrustLaw
from tether_env.reproduction.orbit import HOLD_TOLERANCE_KM, OrbitRun, RunDiagnostics, Trim

LAW_STYLE = MappingProxyType(
    {
        ThrustLaw.HELD: MappingProxyType({"color": "tab:red", "label": "thrust held"}),
        ThrustLaw.BULGE_TRACKING: MappingProxyType({"color": "tab:blue", "label": "thrust tracks the bulge"}),
    }
)
OFFSET_MARKER = MappingProxyType({0.0: ("o", "0 km start"), 10e3: ("s", "+10 km start")})
REASON_COLOR = MappingProxyType(
    {
        REASONS[SLACK_TETHER]: "tab:red",
        REASONS[FLIPPED_PROBE]: "tab:purple",
        REASONS[ALTITUDE_ERROR]: "tab:orange",
        REASONS[NON_FINITE]: "k",
    }
)


def fig_equilibria(grid: Mapping[float, tuple[Branch, list]], path: Path) -> None:
    """Fig. 3: the equilibrium altitude against lambda for every tether length of ``grid``, the folds marked."""
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    for length, (branch, _) in grid.items():
        pts = [e for e in branch.curve if abs(e.lam) <= 1.0]
        (line,) = ax.plot([e.lam for e in pts], [e.altitude_m / 1e3 for e in pts], label=f"{length / 1e3:.0f} km")
        if branch.fold is not None:
            for e, marker in ((branch.fold, "+"), (branch.return_fold, "x")):
                ax.plot(e.lam, e.altitude_m / 1e3, marker, color=line.get_color(), ms=10)
    ax.set_xlabel("attachment point lambda")
    ax.set_ylabel("equilibrium probe altitude (km)")
    ax.set_title(
        "Fig. 3: equilibrium probe altitudes\n(+: fold where the low branch ends, x: fold where the high branch starts)"
    )
    ax.legend(title="tether length")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fig_open_loop(
    t: NDArray[np.float64], nonlinear: NDArray[np.float64], linear: ClosedLoopRun, eq: Equilibrium, path: Path
) -> None:
    """Fig. 4: the +1 km perturbation with fixed inputs, the nonlinear states ``nonlinear`` (n, 8) at ``t``
    beside the linear run."""
    fig = Figure(figsize=(7, 6))
    a1, a2 = fig.subplots(2, 1)
    a1.plot(t, (nonlinear[:, R] - eq.x[R]) / 1e3, label="nonlinear")
    a1.plot(t, linear.altitude_error_m / 1e3, "--", label="linear")
    a1.set_ylabel("probe altitude error (km)")
    a1.set_title("Fig. 4: +1 km radius perturbation, fixed thrust and lambda = 0.5")
    a1.legend()
    close = t <= 300.0
    a2.plot(t[close], np.degrees(nonlinear[close, THETA_P] - eq.x[THETA_P]), label="nonlinear")
    a2.plot(t[close], np.degrees(linear.x[close, THETA_P] - eq.x[THETA_P]), "--", label="linear")
    a2.set_ylabel("probe angle error (deg), close-up")
    a2.set_xlabel("time (s)")
    a2.set_xlim(0, min(t[-1], 300))
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _locus(
    ax: Axes, locus: list[dict], modes: tuple[str, ...], show_after: bool, positive_imag_only: bool = False
) -> None:
    for mode in modes:
        for after in (False, True) if show_after else (False,):
            pts = [
                complex(*ev)
                for row in locus
                if row["after_transition"] == after
                for ev, lab in zip(row["eigenvalues"], row["mode_labels"], strict=True)
                if lab == mode and (not positive_imag_only or ev[1] >= 0)
            ]
            if pts:
                ax.plot(
                    [p.real for p in pts],
                    [p.imag for p in pts],
                    "." if not after else "1",
                    ms=3,
                    label=f"{mode}{' (after transition)' if after else ''}",
                )
    shown = locus if show_after else [row for row in locus if not row["after_transition"]]
    for row, marker, name in _locus_markers(shown):
        evs = [complex(*ev) for ev, lab in zip(row["eigenvalues"], row["mode_labels"], strict=True) if lab in modes]
        ax.plot([e.real for e in evs], [e.imag for e in evs], marker, color="k", ms=8, mfc="none", label=name)
    ax.axvline(0.0, color="grey", lw=0.8)
    ax.set_xlabel("real part (1/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _locus_markers(locus: list[dict]) -> list[tuple[dict, str, str]]:
    lams = np.array([row["lambda"] for row in locus])
    marks = [
        (locus[int(np.argmin(lams))], "x", "lambda = -1"),
        (locus[int(np.argmin(np.abs(lams)))], "o", "lambda = 0"),
    ]
    before = [row for row in locus if not row["after_transition"]]
    after = [row for row in locus if row["after_transition"]]
    if after:
        marks.append((before[-1], "+", "transition start"))
    marks.append((max(locus, key=lambda r: r["lambda"]) if not after else after[-1], "*", "lambda = +1"))
    return marks


def fig_loci(loci: Mapping[int, list[dict]], outdir: Path) -> list[str]:
    """Fig. 5 to 9: the root loci of ``loci`` (by tether length in km: 210 and 300) in ``outdir``; the file names."""
    specs = [
        (5, 210, ("plate",), True, None, "Fig. 5: all roots of the plate mode, 210 km"),
        (6, 210, ("plate",), False, "close", "Fig. 6: plate roots before the transition, 210 km"),
        (7, 210, ("libration", "orbital_rate_coupling", "radial"), True, None, "Fig. 7: non-plate roots, 210 km"),
        (8, 300, ("plate",), False, None, "Fig. 8: plate roots (after the transition not shown), 300 km"),
        (9, 300, ("libration", "orbital_rate_coupling", "radial"), True, None, "Fig. 9: non-plate roots, 300 km"),
    ]
    names = {
        5: "210km_plate_roots",
        6: "210km_plate_roots_before_transition",
        7: "210km_nonplate_roots",
        8: "300km_plate_roots",
        9: "300km_nonplate_roots",
    }
    files = []
    for num, length, modes, after, zoom, title in specs:
        fig = Figure(figsize=(7, 4.5))
        ax = fig.subplots()
        locus = loci[length]
        _locus(ax, locus, modes, after, positive_imag_only=zoom is not None)
        if zoom:
            re = [
                ev[0]
                for row in locus
                if not row["after_transition"]
                for ev, lab in zip(row["eigenvalues"], row["mode_labels"], strict=True)
                if lab == "plate"
            ]
            ax.set_xlim(1.2 * min(re), 1.2 * max(re))
        ax.set_title(title)
        fig.tight_layout()
        files.append(f"fig{num:02d}_{names[num]}.png")
        fig.savefig(outdir / files[-1], dpi=120)
    return files


def fig_closed_loop(run: ClosedLoopRun, linear: ClosedLoopRun | None, eq: Equilibrium, title: str, path: Path) -> None:
    """Fig. 10 and 11: altitude error, tether angle and lambda of a closed-loop run (and its linear twin)."""
    fig = Figure(figsize=(7, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    hours = run.t / 3600.0
    axes[0].plot(hours, run.altitude_error_m / 1e3, label="nonlinear, lambda saturated")
    if linear is not None:
        axes[0].plot(linear.t / 3600.0, linear.altitude_error_m / 1e3, "--", label="linear")
    axes[0].set_ylabel("probe altitude error (km)")
    axes[0].axhspan(-1, 1, color="green", alpha=0.08)
    axes[0].legend()
    axes[1].plot(hours, np.degrees(run.x[:, THETA_T] - eq.x[THETA_T]), label="nonlinear")
    if linear is not None:
        axes[1].plot(linear.t / 3600.0, np.degrees(linear.x[:, THETA_T] - eq.x[THETA_T]), "--", label="linear")
    axes[1].set_ylabel("tether angle error (deg)")
    axes[2].plot(hours, run.lam)
    axes[2].set_ylabel("lambda applied")
    axes[2].set_xlabel("time (h)")
    axes[0].set_title(title)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fig_orbit_phases(
    sweeps: Mapping[str, list[OrbitRun]], period: float, orbits: float, bulge: float, path: Path
) -> None:
    """Fig. 12: per thrust law, the error after the recovery and the end of each run of the phase sweep
    (``orbits`` orbits of ``period`` s, bulge amplitude ``bulge``)."""
    fig = Figure(figsize=(12, 7.5))
    axes = fig.subplots(2, 2, sharex=True, gridspec_kw={"height_ratios": (1.4, 1.0)})
    ticks = np.arange(0, 2 * np.pi + 0.01, np.pi / 4)
    tick_labels = ["0", "pi/4", "pi/2", "3pi/4", "pi", "5pi/4", "3pi/2", "7pi/4", "2pi"]
    for col, (law, runs) in enumerate(sweeps.items()):
        top, bottom = axes[0, col], axes[1, col]
        for offset, (marker, label) in OFFSET_MARKER.items():
            mine = [r for r in runs if r.offset_m == offset]
            shift = 0.05 if offset else -0.05
            ok = [r for r in mine if not r.termination]
            lost = [r for r in mine if r.termination]
            if ok:
                errors, ends = [r.max_error_after_recovery_km for r in ok], [r.run.t[-1] / period for r in ok]
                for ax, values in ((top, errors), (bottom, ends)):
                    x = [r.apex_phase_rad + shift for r in ok]
                    ax.plot(x, values, marker, color="tab:green", ms=8, label=f"{label}, ran to the end")
            if lost:
                top.plot(
                    [r.apex_phase_rad + shift for r in lost],
                    [r.max_error_after_recovery_km for r in lost],
                    marker,
                    color="tab:red",
                    mfc="none",
                    mew=2,
                    ms=8,
                    label=f"{label}, lost (max until the stop)",
                )
            for reason in sorted({r.termination for r in lost}):
                these = [r for r in lost if r.termination == reason]
                bottom.plot(
                    [r.apex_phase_rad + shift for r in these],
                    [r.termination_time_s / period for r in these],
                    marker,
                    color=REASON_COLOR.get(reason, "k"),
                    ms=8,
                    label=f"{label}, lost: {reason.replace('_', ' ')}",
                )
        top.axhline(HOLD_TOLERANCE_KM, color="k", ls="--", lw=1)
        top.text(
            0.01, HOLD_TOLERANCE_KM * 1.1, "paper's claim: within 1 km", fontsize=8, transform=top.get_yaxis_transform()
        )
        top.set_yscale("log")
        top.set_ylim(0.1, 30)
        held = sum(r.holds() for r in runs)
        top.set_title(f"{LAW_STYLE[law]['label']}: {held} of {len(runs)} runs hold within 1 km")
        top.set_ylabel(f"max |altitude error| after {RECOVERY_S:.0f} s (km)")
        bottom.set_ylim(0, orbits * 1.1)
        bottom.set_ylabel("end of the run (orbits)")
        bottom.set_xlabel("bulge apex longitude ahead of the start (rad)")
        bottom.set_xticks(ticks)
        bottom.set_xticklabels(tick_labels)
        for a in (top, bottom):
            a.grid(alpha=0.3)
            a.legend(fontsize=7, loc="lower right" if a is bottom else "upper right", ncol=2 if a is bottom else 1)
    fig.suptitle(
        f"The paper's continuous LQR over {orbits:g} orbits with a {100 * bulge:.0f}% diurnal bulge, "
        "at every apex phase",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _shade_above_fold(ax: Axes, t_h: np.ndarray, f: np.ndarray, f_star: float) -> None:
    """Shade the times where the bulge factor exceeds the held-thrust trim's limit."""
    above = np.concatenate([[0], (f > f_star).astype(int), [0]])
    edges = np.flatnonzero(np.diff(above))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t_h[a], t_h[b - 1], color="tab:red", alpha=0.1, lw=0)


def fig_orbit_mechanism(
    cases: Mapping[str, OrbitRun],
    diagnostics: Mapping[str, RunDiagnostics],
    eq: Equilibrium,
    factors: Sequence[float],
    trims: Mapping[str, Sequence[Trim | None]],
    curve: Sequence[Trim],
    fold: Trim | None,
    bulge: float,
    path: Path,
) -> None:
    """Fig. 13: why the held thrust loses the probe: the failing run beside the bulge-tracking one (per law of
    ``cases``), and the quasi-static trims at the density factors ``factors`` with the held branch ``curve``
    and its ``fold``."""
    fig = Figure(figsize=(15, 13.5))
    grid = fig.add_gridspec(6, 2, width_ratios=(1.6, 1.0), height_ratios=(0.6, 1, 1, 1, 1, 1))
    left = [fig.add_subplot(grid[0, 0])]
    left += [fig.add_subplot(grid[i, 0], sharex=left[0]) for i in range(1, 6)]
    f_star = fold.density_factor if fold is not None else math.inf
    f_grid = np.array(factors)

    def trim_at(law: str, key: str, f: np.ndarray) -> np.ndarray:
        vals = np.array([np.nan if t is None else getattr(t, key) for t in trims[law]])
        return np.interp(f, f_grid, vals, left=np.nan, right=np.nan)

    held = diagnostics[ThrustLaw.HELD]
    t_ref = held.t / 3600.0
    left[0].plot(t_ref, held.bulge_factor, color="k", lw=1.2)
    left[0].axhline(f_star, color="tab:red", ls="--", lw=1)
    left[0].text(
        0.005,
        f_star + 0.01,
        f"f* = {f_star:.4f}: no held-thrust trim above",
        fontsize=8,
        color="tab:red",
        transform=left[0].get_yaxis_transform(),
        va="bottom",
    )
    left[0].set_ylabel("bulge factor f\nat the probe")
    for law, case in cases.items():
        d = diagnostics[law]
        style = LAW_STYLE[law]
        t_h = d.t / 3600.0
        stop = (
            f" (lost: {case.termination.replace('_', ' ')} at {case.termination_time_s:.0f} s)"
            if case.termination
            else ""
        )
        left[1].plot(t_h, case.run.altitude_error_m / 1e3, color=style["color"], label=style["label"] + stop)
        left[2].plot(t_h, case.run.lam, color=style["color"], lw=1.0, label=f"{style['label']}: applied")
        left[2].plot(
            t_h,
            trim_at(law, "lam", d.bulge_factor),
            ":",
            color=style["color"],
            lw=1.8,
            label=f"{style['label']}: quasi-static trim at f(t)",
        )
        left[3].plot(t_h, d.theta_t_deviation_rad, color=style["color"])
        left[3].plot(t_h, trim_at(law, "theta_t", d.bulge_factor) - eq.x[THETA_T], ":", color=style["color"], lw=1.8)
        left[4].plot(t_h, d.tension_N, color=style["color"])
        left[5].plot(t_h, d.energy_rate_W / 1e6, color=style["color"], label=style["label"])
    for a in left:
        _shade_above_fold(a, t_ref, held.bulge_factor, f_star)
        a.grid(alpha=0.3)
    for a in left[:-1]:
        a.tick_params(labelbottom=False)
    left[0].set_title(
        "Apex at pi/2, start +10 km (Fig. 11's start). Shaded: f > f*, where no trim exists with the thrust held",
        fontsize=10,
    )
    left[1].set_ylim(-5, 5)
    left[1].text(0.005, 0.9, "starts at +10 km (off scale)", fontsize=8, transform=left[1].transAxes, va="top")
    left[1].set_ylabel("altitude error (km)")
    left[1].legend(fontsize=8, loc="lower left")
    left[2].set_ylabel("lambda")
    left[2].set_ylim(-1.1, 1.7)
    left[2].set_yticks([-1.0, -0.5, 0.0, 0.5, 1.0])
    left[2].axhline(0.0, color="k", lw=0.8)
    left[2].text(
        0.005,
        0.05,
        "lambda = 0: the edge-on plate's force has zero slope, lambda loses its authority",
        fontsize=8,
        transform=left[2].get_yaxis_transform(),
    )
    left[2].legend(fontsize=7, loc="upper right", ncol=2)
    left[3].set_ylabel("theta_t - theta_t,eq (rad)\n(> 0: swung back)")
    left[4].set_ylabel("tether tension (N)")
    left[4].axhline(0.0, color="k", lw=0.8)
    left[5].set_ylabel("dE/dt = thrust power\n- drag power (MW)")
    left[5].axhline(0.0, color="k", lw=0.8)
    left[5].set_ylim(-1.0, 1.0)
    left[5].legend(fontsize=8, loc="lower left")
    left[5].set_xlabel("time (h)")

    right_top = fig.add_subplot(grid[0:2, 1])
    right_mid = fig.add_subplot(grid[2:4, 1], sharex=right_top)
    right_bot = fig.add_subplot(grid[4:6, 1])
    second = [c for c in curve if fold is None or c.lam < fold.lam]
    for law in trims:
        style = LAW_STYLE[law]
        ok = [(f, t) for f, t in zip(factors, trims[law], strict=True) if t is not None]
        right_top.plot([f for f, _ in ok], [t.lam for _, t in ok], color=style["color"], lw=2, label=style["label"])
        right_mid.plot([f for f, _ in ok], [t.theta_t - eq.x[THETA_T] for _, t in ok], color=style["color"], lw=2)
    right_top.plot(
        [c.density_factor for c in second],
        [c.lam for c in second],
        "--",
        color="tab:red",
        label="thrust held: second branch (swung back)",
    )
    right_mid.plot(
        [c.density_factor for c in second], [c.theta_t - eq.x[THETA_T] for c in second], "--", color="tab:red"
    )
    if fold is not None:
        right_top.plot(fold.density_factor, fold.lam, "k*", ms=12, label=f"fold, f* = {fold.density_factor:.4f}")
        right_mid.plot(fold.density_factor, fold.theta_t - eq.x[THETA_T], "k*", ms=12)
    for a in (right_top, right_mid):
        a.axvspan(f_star, 1.4, color="tab:red", alpha=0.1, lw=0)
        for f in (1 - bulge, 1 + bulge):
            a.axvline(f, color="k", lw=0.8, ls=":")
        a.grid(alpha=0.3)
    right_top.text(f_star + 0.01, 0.97, "no trim with\nthe thrust held", fontsize=9, color="tab:red", va="top")
    right_top.set_ylabel("trim lambda")
    right_top.set_ylim(-1.05, 1.05)
    right_top.legend(fontsize=8, loc="lower left")
    right_top.set_title(
        "Quasi-static trim: probe at the equilibrium altitude, density x f\n(dotted: the 25% bulge's range of f)",
        fontsize=10,
    )
    right_top.tick_params(labelbottom=False)
    right_mid.set_ylabel("trim theta_t - theta_t,eq (rad)")
    right_mid.set_xlabel("density factor f at the probe")
    right_mid.set_xlim(0.6, 1.4)
    for law in trims:
        d = diagnostics[law]
        style = LAW_STYLE[law]
        t_h = d.t / 3600.0
        right_bot.plot(t_h, d.thrust_power_W / 1e6, color=style["color"], label=f"{style['label']}: thrust power")
        right_bot.plot(
            t_h, -d.aero_power_W / 1e6, ":", color=style["color"], lw=1.8, label=f"{style['label']}: drag power"
        )
    _shade_above_fold(right_bot, t_ref, held.bulge_factor, f_star)
    right_bot.set_ylim(0.5, 2.5)
    right_bot.set_ylabel("power (MW)")
    right_bot.set_xlabel("time (h)")
    right_bot.set_title("Held thrust cannot follow the drag: the energy deficit swings the tether back", fontsize=10)
    right_bot.legend(fontsize=7, loc="upper left")
    right_bot.grid(alpha=0.3)
    fig.suptitle(
        "Why the held thrust loses the probe: one input (lambda) cannot both hold the lift and balance the drag;\n"
        "the tether swings back, lambda is driven to 0 and below (where it loses its authority), the tension decays",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fig_flexible_shapes(rigid: Equilibrium, flexible: Mapping[str, Any], path: Path) -> None:
    """The rod's and the flexible tethers' equilibrium shapes from the attachment point, whole and near the
    probe (km, the probe's vertical up, along-track across); ``flexible`` maps names to
    :class:`tether_env.analysis.flexible.FlexibleEquilibrium`."""
    from tether_env.physics import bead
    from tether_env.physics.model import pack_params

    fig = Figure(figsize=(10, 5))
    whole, near = fig.subplots(1, 2)
    l_t = rigid.model.system.l_t
    rod = np.array([[0.0, 0.0], [l_t * np.sin(rigid.x[THETA_T]), l_t * np.cos(rigid.x[THETA_T])]]) / 1e3
    for ax in (whole, near):
        ax.plot(rod[:, 0], rod[:, 1], "k-", lw=2, label=f"rigid rod (theta_t = {rigid.x[THETA_T]:.2f} rad)")
    for name, eq in flexible.items():
        n = eq.tether.n_segments
        ax0, ay0, _, _ = bead.attachment(eq.y, pack_params(eq.model))
        beads = eq.y[bead.BEADS : bead.BEADS + 2 * n].reshape(n, 2) - (ax0, ay0)
        shape = np.vstack([[0.0, 0.0], beads])[:, ::-1] / 1e3  # (along-track, up), km
        for ax in (whole, near):
            ax.plot(shape[:, 0], shape[:, 1], ".-", ms=4, label=f"{name} (bow {eq.bow_m / 1e3:.1f} km)")
    near.set_xlim(-1.0, 15.0)
    near.set_ylim(-1.0, 30.0)
    whole.set_title("equilibrium shapes, 300 km, lambda = 0.5")
    near.set_title("near the probe")
    for ax in (whole, near):
        ax.set_xlabel("along-track from the attachment point (km)")
        ax.set_ylabel("up from the attachment point (km)")
        ax.grid(alpha=0.3)
    whole.set_aspect("equal")
    near.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
