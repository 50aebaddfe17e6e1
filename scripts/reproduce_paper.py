"""Reproduce Biswell & Puig-Suari (1999): equilibria, eigenvalues, controllability, LQR, Fig. 3-11.

    python -m scripts.reproduce_paper --out reproduction

writes into ``--out``:

* ``report.json``: every computed number (keys documented in the README; the ``orbit`` section below);
* ``report.md``: the paper's published numbers beside ours, with relative differences, and the whole-orbit
  section;
* ``fig03_equilibria.png`` ... ``fig11_lqr_bulge.png``: the content of the paper's Fig. 3 to 11;
* ``fig12_orbit_phases.png``: the paper's continuous LQR over two orbits at every apex phase of the bulge, for
  the thrust held (the paper's case) and following the bulge: the error after the recovery, and when a run
  was lost;
* ``fig13_orbit_mechanism.png``: why the held thrust loses the probe: one failing run (apex pi/2, +10 km)
  beside the same run with bulge-tracking thrust (altitude error, lambda, tether angle, tension, energy
  rate, thrust and drag power), and the quasi-static trim lambda(f), theta_t(f) with the region where no
  held-thrust trim exists;
* ``fig10_timeseries.csv`` and ``fig11_timeseries.csv``: the closed-loop runs.

Options: ``--orbits`` (length of the Fig. 10/11 runs, >= 3) and ``--orbit-phases N`` (apex phases of the
whole-orbit sweep, default 8). The whole command takes about 12 s on the project's 2-core machine (measured),
of which the whole-orbit section takes about 7 s (32 two-orbit runs: 3 s).

``report.json["orbit"]`` (:mod:`tether_env.analysis.orbit`; NaN written as null):

* ``bulge_amplitude``, ``orbits``, ``orbital_period_s``, ``recovery_s``, ``hold_tolerance_km``,
  ``apex_phases_rad``, ``offsets_km``, ``sweep_wall_time_s``: the set-up;
* ``runs[law]`` for law in ``held``, ``bulge_tracking``: one row per offset and phase, with ``apex_phase_rad``,
  ``offset_km``, ``termination`` ("" or slack_tether / flipped_probe / altitude_error / non_finite),
  ``termination_time_s``, ``max_error_after_recovery_km``, ``residual_oscillation_km`` (half peak-to-peak
  over the last orbit, null when the run stopped), ``holds_within_1km``, ``wall_time_s``;
* ``summary[law]``: ``runs``, ``hold``, ``terminated``, ``reasons``, ``max_error_after_recovery_km`` (over
  the runs that ran to the end), ``failing_phases_rad``, ``worst`` (a row), ``wall_time_s``;
* ``mechanism_case``: the runs of Fig. 13 (``apex_phase_rad``, ``offset_km``, and a row per law);
* ``trim``: ``density_factors``; ``held`` and ``bulge_tracking`` (per factor: ``lambda``, ``theta_t_rad``,
  ``theta_t_deviation_rad``, ``theta_p_rad``, ``phidot_rad_s``, ``phidot_relative_change``, ``residual``, or
  null where no trim exists on the branch from f = 1); ``held_fold`` and ``bulge_tracking_fold`` (the trim at
  the largest f with one, null when none up to 1.4); ``held_branch_in_lambda`` (the branch traced in lambda,
  through the fold); ``held_min_residual_beyond_fold`` (per f beyond the fold: ``min_residual`` over the whole
  admissible box, its ``residuals`` by component, ``roots`` found); ``orbit_fraction_above_fold`` (the part
  of each orbit where the bulge factor exceeds the fold's).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from scripts.provenance import git_commit, package_versions
from tether_env.analysis.calibration import PAPER_PLATE_EIGENVALUE, calibrate_probe
from tether_env.analysis.equilibrium import Branch, Equilibrium, equilibrium_at, equilibrium_grid
from tether_env.analysis.linearize import LinearModel, linearize
from tether_env.analysis.lqr import (
    PAPER_Q,
    PAPER_R,
    ClosedLoopRun,
    LQRDesign,
    altitude_metrics,
    design_lqr,
    simulate_linear,
    simulate_nonlinear,
)
from tether_env.analysis.modes import MODES, controllability, modal_analysis
from tether_env.analysis.orbit import (
    HOLD_TOLERANCE_KM,
    RECOVERY_S,
    OrbitRun,
    Trim,
    evenly_spaced_phases,
    min_trim_residual,
    orbit_plant,
    orbit_run,
    orbital_period_s,
    phase_sweep,
    run_diagnostics,
    sweep_summary,
    trim_fold,
    trim_lambda_curve,
    trim_sweep,
)
from tether_env.physics.model import simulate_ivp
from tether_env.physics.params import TetherModel
from tether_env.physics.state import THETA_P, THETA_T, R

log = logging.getLogger("reproduce_paper")

LENGTHS_KM = (180, 210, 240, 270, 300)
LAMBDAS = tuple(round(-1.0 + 0.05 * i, 2) for i in range(41))
NOMINAL_LENGTH_KM = 300
NOMINAL_LAMBDA = 0.5
BULGE = 0.25
FIG4_DURATION_S = 1200.0

# Published numbers (MODELING.md), 300 km and lambda = 0.5.
PAPER = {
    "altitude_km": 75.0,
    "thrust_radial_N": 212.0,
    "thrust_along_N": 374.0,
    "orbital_rate_rad_s": 9.5e-4,
    "eigenvalues": {
        "plate": PAPER_PLATE_EIGENVALUE,
        "radial": 2.51e-3 + 0j,
        "orbital_rate_coupling": -1.36e-3 + 5.61e-3j,
        "libration": -2.50e-4 + 1.57e-3j,
    },
    "K": (8.4e-4, -8.30, -4.36, 0.13, 1.1e5, 2.6e3, -3.3e2),
    "plate_after_transition": 0.34,
}
# Eq. 14 rows 4-7 and Eq. 15 rows 4-7 (rows 1-3 are the kinematics; row 3's extra entry is an OCR error).
PAPER_A_N_ROWS = {
    3: (-4.7e-2, -1.1e-4, 8.6e-4, 8.3e-4, 2.2e-3, 1.5e-5, -3.5e-4),
    4: (1.9e-2, 3.8e-4, 1.6e-3, 3.0e-4, -8.0e-5, 2.7e-6, 1.0e-10),
    5: (3.7e-2, -8.1e-3, -3.2e-2, -4.0e-2, 7.6e-4, 1.1e-3, -2.1e-8),
    6: (1.5e5, -5.9e2, -5.2e3, -6.2e3, -5.2e2, 2.3e2, -1.2e-3),
}
PAPER_B_N = (0.0, 0.0, 0.0, 7.6e-5, 6.5e-5, -1.1e-3, -2.4e2)


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _equilibrium_summary(eq: Equilibrium) -> dict:
    return {
        "altitude_km": eq.altitude_m / 1e3,
        "thrust_radial_N": float(eq.u[1]),
        "thrust_along_N": float(eq.u[2]),
        "orbital_rate_rad_s": eq.orbital_rate,
        "theta_t_rad": float(eq.x[THETA_T]),
        "theta_p_rad": float(eq.x[THETA_P]),
    }


def _equilibrium_row(length_km: float, lam: float, found: tuple[Equilibrium, str] | None) -> dict:
    if found is None:
        return {"tether_length_km": length_km, "lambda": lam, "converged": False}
    eq, branch = found
    lm = linearize(eq)
    ma = modal_analysis(lm.A)
    ctrb = controllability(lm)
    return {
        "tether_length_km": length_km,
        "lambda": lam,
        "converged": True,
        "branch": branch,
        **_equilibrium_summary(eq),
        "eigenvalues": _pairs(ma.eigenvalues),
        "mode_labels": list(ma.labels),
        "controllable": {k: v["controllable"] for k, v in ctrb.items()},
        "pbh_margin": {k: v["margin"] for k, v in ctrb.items()},
    }


def _root_locus(branch: Branch) -> list[dict]:
    """Eigenvalues along the whole traced branch, in theta_p order."""
    out = []
    fold_theta = branch.fold.x[THETA_P] if branch.fold is not None else np.inf
    for eq in branch.curve:
        if abs(eq.lam) > 1.0:
            continue
        ma = modal_analysis(linearize(eq).A)
        out.append(
            {
                "lambda": eq.lam,
                "altitude_km": eq.altitude_m / 1e3,
                "after_transition": bool(eq.x[THETA_P] > fold_theta),
                "eigenvalues": _pairs(ma.eigenvalues),
                "mode_labels": list(ma.labels),
            }
        )
    return out


def _plate_stability(locus: list[dict]) -> dict[str, float]:
    """Fractions of the low-branch points where the plate mode is stable (lambda < 0) and unstable
    (0 < lambda <= 0.5): the paper's Fig. 8 statements."""

    def plate_real(row: dict) -> float:
        return max(ev[0] for ev, lab in zip(row["eigenvalues"], row["mode_labels"], strict=True) if lab == "plate")

    low = [row for row in locus if not row["after_transition"]]
    neg = [plate_real(r) < 0 for r in low if r["lambda"] < -1e-9]
    small = [plate_real(r) > 0 for r in low if 1e-9 < r["lambda"] <= 0.5]
    return {
        "stable_fraction_lambda_negative": float(np.mean(neg)),
        "unstable_fraction_lambda_0_to_0.5": float(np.mean(small)),
    }


def _run_csv(path: Path, run: ClosedLoopRun, linear: ClosedLoopRun | None = None) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        header = ["t_s", "altitude_error_km", "theta_t_rad", "theta_p_rad", "lambda"]
        w.writerow(header + (["linear_altitude_error_km"] if linear is not None else []))
        for i, t in enumerate(run.t):
            row = [t, run.altitude_error_m[i] / 1e3, run.x[i, THETA_T], run.x[i, THETA_P], run.lam[i]]
            if linear is not None:
                row.append(float(np.interp(t, linear.t, linear.altitude_error_m)) / 1e3)
            w.writerow([f"{v:.9g}" for v in row])


# ---------------------------------------------------------------------------------------------- figures


def _fig_equilibria(grid: dict[float, tuple[Branch, list]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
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
    plt.close(fig)


def _fig4(t, nonlinear, linear, eq: Equilibrium, path: Path) -> None:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6))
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
    plt.close(fig)


def _locus(ax, locus: list[dict], modes: tuple[str, ...], show_after: bool, positive_imag_only: bool = False) -> None:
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


def _locus_markers(locus: list[dict]):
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


def _fig_loci(loci: dict[int, list[dict]], outdir: Path) -> None:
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
    for num, length, modes, after, zoom, title in specs:
        fig, ax = plt.subplots(figsize=(7, 4.5))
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
        fig.savefig(outdir / f"fig{num:02d}_{names[num]}.png", dpi=120)
        plt.close(fig)


def _fig_closed_loop(run: ClosedLoopRun, linear: ClosedLoopRun | None, eq: Equilibrium, title: str, path: Path):
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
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
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- whole orbit

THRUST_LAWS = ("held", "bulge_tracking")
ORBIT_RUN_ORBITS = 2.0
ORBIT_OFFSETS_M = (0.0, 10e3)
MECHANISM_PHASE_RAD = 0.5 * math.pi  # the failing held-thrust case shown in Fig. 13, from +10 km
MECHANISM_OFFSET_M = 10e3
TRIM_FACTORS = tuple(round(0.6 + 0.01 * i, 2) for i in range(81))
TRIM_RESIDUAL_FACTORS = (1.077, 1.1, 1.2, 1.3, 1.4)
LAW_STYLE = {
    "held": {"color": "tab:red", "label": "thrust held"},
    "bulge_tracking": {"color": "tab:blue", "label": "thrust tracks the bulge"},
}
OFFSET_MARKER = {0.0: ("o", "0 km start"), 10e3: ("s", "+10 km start")}
REASON_COLOR = {
    "slack_tether": "tab:red",
    "flipped_probe": "tab:purple",
    "altitude_error": "tab:orange",
    "non_finite": "k",
}


def _json_safe(value):
    """NaN and infinities as None, recursively (report.json stays standard JSON in this section)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _orbit_section(design: LQRDesign, n_phases: int, out: Path) -> tuple[dict, list[str]]:
    """The whole-orbit sweep, the mechanism case, the quasi-static trims, Fig. 12 and Fig. 13."""
    eq = design.linear_model.equilibrium
    period = orbital_period_s(eq)
    phases = evenly_spaced_phases(n_phases)
    start = time.perf_counter()
    sweeps = {law: phase_sweep(design, phases, ORBIT_OFFSETS_M, law, BULGE, ORBIT_RUN_ORBITS) for law in THRUST_LAWS}
    sweep_s = time.perf_counter() - start
    cases = {
        law: orbit_run(design, MECHANISM_PHASE_RAD, MECHANISM_OFFSET_M, law, BULGE, ORBIT_RUN_ORBITS)
        for law in THRUST_LAWS
    }
    diagnostics = {
        law: run_diagnostics(case.run, design, orbit_plant(eq.model, law, MECHANISM_PHASE_RAD, BULGE))
        for law, case in cases.items()
    }
    trims = {law: trim_sweep(eq, TRIM_FACTORS, law) for law in THRUST_LAWS}
    fold = trim_fold(eq, "held")
    lambdas = [round(-1.0 + 0.01 * i, 2) for i in range(201)]
    curve = [c for c in trim_lambda_curve(eq, lambdas, "held") if c is not None]
    beyond = [
        min_trim_residual(eq, f, "held") for f in TRIM_RESIDUAL_FACTORS if fold is None or f > fold.density_factor
    ]
    tracking_fold = trim_fold(eq, "bulge_tracking")
    f_star = fold.density_factor if fold is not None else math.inf
    above = math.acos(min(1.0, (f_star - 1.0) / BULGE)) / math.pi if math.isfinite(f_star) else 0.0
    figures = ["fig12_orbit_phases.png", "fig13_orbit_mechanism.png"]
    _fig_orbit_phases(sweeps, period, out / figures[0])
    _fig_orbit_mechanism(cases, diagnostics, eq, trims, curve, fold, out / figures[1])
    section = {
        "bulge_amplitude": BULGE,
        "orbits": ORBIT_RUN_ORBITS,
        "orbital_period_s": period,
        "recovery_s": RECOVERY_S,
        "hold_tolerance_km": HOLD_TOLERANCE_KM,
        "apex_phases_rad": phases.tolist(),
        "offsets_km": [o / 1e3 for o in ORBIT_OFFSETS_M],
        "sweep_wall_time_s": sweep_s,
        "runs": {law: [r.as_dict() for r in runs] for law, runs in sweeps.items()},
        "summary": {law: sweep_summary(runs) for law, runs in sweeps.items()},
        "mechanism_case": {
            "apex_phase_rad": MECHANISM_PHASE_RAD,
            "offset_km": MECHANISM_OFFSET_M / 1e3,
            **{law: case.as_dict() for law, case in cases.items()},
        },
        "trim": {
            "density_factors": list(TRIM_FACTORS),
            "held": [t.as_dict() if t is not None else None for t in trims["held"]],
            "bulge_tracking": [t.as_dict() if t is not None else None for t in trims["bulge_tracking"]],
            "held_fold": fold.as_dict() if fold is not None else None,
            "bulge_tracking_fold": tracking_fold.as_dict() if tracking_fold is not None else None,
            "held_branch_in_lambda": [c.as_dict() for c in curve],
            "held_min_residual_beyond_fold": beyond,
            "orbit_fraction_above_fold": above,
        },
    }
    return _json_safe(section), figures


def _fig_orbit_phases(sweeps: dict[str, list[OrbitRun]], period: float, path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True, gridspec_kw={"height_ratios": (1.4, 1.0)})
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
                top.plot(
                    [r.apex_phase_rad + shift for r in ok],
                    [r.max_error_after_recovery_km for r in ok],
                    marker,
                    color="tab:green",
                    ms=8,
                    label=f"{label}, ran to the end",
                )
                bottom.plot(
                    [r.apex_phase_rad + shift for r in ok],
                    [r.run.t[-1] / period for r in ok],
                    marker,
                    color="tab:green",
                    ms=8,
                    label=f"{label}, ran to the end",
                )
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
        bottom.set_ylim(0, ORBIT_RUN_ORBITS * 1.1)
        bottom.set_ylabel("end of the run (orbits)")
        bottom.set_xlabel("bulge apex longitude ahead of the start (rad)")
        bottom.set_xticks(ticks)
        bottom.set_xticklabels(tick_labels)
        for a in (top, bottom):
            a.grid(alpha=0.3)
            a.legend(fontsize=7, loc="lower right" if a is bottom else "upper right", ncol=2 if a is bottom else 1)
    fig.suptitle(
        f"The paper's continuous LQR over {ORBIT_RUN_ORBITS:g} orbits with a {100 * BULGE:.0f}% diurnal bulge, "
        "at every apex phase",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _shade_above_fold(ax, t_h: np.ndarray, f: np.ndarray, f_star: float) -> None:
    """Shade the times where the bulge factor exceeds the held-thrust trim's limit."""
    above = np.concatenate([[0], (f > f_star).astype(int), [0]])
    edges = np.flatnonzero(np.diff(above))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t_h[a], t_h[b - 1], color="tab:red", alpha=0.1, lw=0)


def _fig_orbit_mechanism(cases, diagnostics, eq: Equilibrium, trims, curve: list[Trim], fold, path: Path) -> None:
    fig = plt.figure(figsize=(15, 13.5))
    grid = fig.add_gridspec(6, 2, width_ratios=(1.6, 1.0), height_ratios=(0.6, 1, 1, 1, 1, 1))
    left = [fig.add_subplot(grid[0, 0])]
    left += [fig.add_subplot(grid[i, 0], sharex=left[0]) for i in range(1, 6)]
    f_star = fold.density_factor if fold is not None else math.inf
    factors = np.array(TRIM_FACTORS)

    def trim_at(law: str, key: str, f: np.ndarray) -> np.ndarray:
        vals = np.array([np.nan if t is None else getattr(t, key) for t in trims[law]])
        return np.interp(f, factors, vals, left=np.nan, right=np.nan)

    held = diagnostics["held"]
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
    for law in THRUST_LAWS:
        style = LAW_STYLE[law]
        ok = [(f, t) for f, t in zip(TRIM_FACTORS, trims[law], strict=True) if t is not None]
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
        for f in (1 - BULGE, 1 + BULGE):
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
    for law in THRUST_LAWS:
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
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- report


def _rel(ours: float, paper: float | str) -> float | None:
    """Relative difference; None where the paper gives a bound (a string) or zero."""
    if isinstance(paper, str) or paper == 0:
        return None
    return (ours - paper) / abs(paper)


def _comparison_rows(nominal: dict, a_n: np.ndarray, b_n: np.ndarray, lqr_K: np.ndarray, extra: dict) -> list[tuple]:
    rows = [
        ("probe altitude at equilibrium (km)", PAPER["altitude_km"], nominal["altitude_km"]),
        ("thrust T_x, radial (N)", PAPER["thrust_radial_N"], nominal["thrust_radial_N"]),
        ("thrust T_y, along-track (N)", PAPER["thrust_along_N"], nominal["thrust_along_N"]),
        ("orbital rate (rad/s)", PAPER["orbital_rate_rad_s"], nominal["orbital_rate_rad_s"]),
    ]
    for mode in MODES:
        p = PAPER["eigenvalues"][mode]
        o = complex(*nominal["modes"][mode])
        rows.append((f"{mode} eigenvalue, real (1/s)", p.real, o.real))
        if p.imag:
            rows.append((f"{mode} eigenvalue, imag (rad/s)", p.imag, o.imag))
    rows.append(("libration frequency / orbital rate", math.sqrt(3.0), extra["libration_ratio"]))
    for i, k in enumerate(PAPER["K"]):
        rows.append((f"LQR gain K[{i}] (paper sign convention: -ours)", k, -lqr_K[i]))
    rows.append(
        (
            "plate roots at lambda = +1 after the transition, 300 km: magnitude (1/s; paper: real, ours: oscillatory)",
            PAPER["plate_after_transition"],
            extra["plate_after_transition_magnitude"],
        )
    )
    rows.append(("Fig. 11 residual altitude oscillation (km)", "< 1", extra["fig11_residual"]))
    for r, vals in PAPER_A_N_ROWS.items():
        for c, v in enumerate(vals):
            rows.append((f"A_n[{r + 1},{c + 1}] (Eq. 14)", v, float(a_n[r, c])))
    for r in range(3, 7):
        rows.append((f"B_n[{r + 1}] (Eq. 15, paper sign convention: -ours)", PAPER_B_N[r], -float(b_n[r])))
    for r in range(3, 7):
        rows.append(
            (
                f"B_n[{r + 1}] / r_cp (per metre of attachment-point travel)",
                PAPER_B_N[r],
                -float(b_n[r]) / extra["r_cp"],
            )
        )
    return rows


def _write_markdown(path: Path, report: dict, rows: list[tuple], elapsed: float) -> None:
    lines = [
        "# Reproduction of Biswell & Puig-Suari (1999)",
        "",
        f"Generated by `python -m scripts.reproduce_paper --out {path.parent}` in {elapsed:.0f} s "
        f"(commit `{report['meta']['git_commit'][:12]}`). 300 km tether, lambda = 0.5 unless stated. "
        "Relative difference = (ours - paper) / |paper|.",
        "",
        "| quantity | paper | ours | rel. diff |",
        "|---|---|---|---|",
    ]
    for name, paper, ours in rows:
        rel = _rel(ours, paper)
        shown = paper if isinstance(paper, str) else f"{paper:.4g}"
        lines.append(f"| {name} | {shown} | {ours:.4g} | {'-' if rel is None else f'{100 * rel:+.1f}%'} |")
    cal = report["calibration"]
    tr = report["transition"]
    ctrb = report["controllability_summary"]
    plate = report["plate_stability_300km"]
    fig10 = report["fig10"]
    lines += [
        "",
        "## Notes",
        "",
        f"- Calibration: r_cp = {cal['r_cp_m']:.4f} m, I_p = {cal['I_p_kg_m2']:.2f} kg m^2 fit the plate mode "
        "to 6.86e-4 +/- 2.22j exactly; every other number follows from the readings of MODELING.md.",
        f"- Controllability (PBH on the balanced normalised system): {ctrb['controllable_points']} of "
        f"{ctrb['points']} equilibria controllable with all inputs and with each input alone; smallest margin "
        f"{ctrb['min_margin']:.2e} (threshold 1e-10).",
        f"- Plate mode, 300 km low branch: stable at {100 * plate['stable_fraction_lambda_negative']:.0f}% "
        "of the points with lambda < 0, unstable at "
        f"{100 * plate['unstable_fraction_lambda_0_to_0.5']:.0f}% of those with 0 < lambda <= 0.5 "
        "(paper: stable for lambda < 0, unstable for small lambda > 0).",
        f"- Unstable modes along the 210 km branch: between {report['unstable_modes_210km']['min']} and "
        f"{report['unstable_modes_210km']['max']} (paper: at least one, up to five).",
    ]
    for length, t in tr.items():
        if t["kind"] == "fold":
            lines.append(
                f"- Altitude transition, {length} km: the low branch folds at lambda = {t['lambda']:.4f} "
                f"(altitude {t['altitude_km']:.1f} km) and the high branch starts at lambda = "
                f"{t['return_lambda']:.4f} ({t['return_altitude_km']:.1f} km); between them three equilibria coexist."
            )
        elif t["kind"] == "steep":
            lines.append(
                f"- Altitude transition, {length} km: no fold; the altitude rises fastest at lambda = "
                f"{t['lambda']:.3f} ({t['altitude_km']:.1f} km)."
            )
    ex = report["tether_drag_exact"]
    lines += [
        f"- Exact normal tether drag instead of Eq. 2-4: altitude {ex['altitude_km']:.2f} km, thrust "
        f"({ex['thrust_radial_N']:.1f}, {ex['thrust_along_N']:.1f}) N, plate {ex['modes']['plate'][0]:.3g} "
        f"+/- {ex['modes']['plate'][1]:.3g}j, radial {ex['modes']['radial'][0]:.3g}. The paper's approximation "
        "applies the whole wind, not its normal component, so it overstates the tether drag.",
        f"- Fig. 10: inside +/-1 km after {fig10['settling_time_s']:.0f} s; max |error| "
        f"{fig10['max_altitude_error_km']:.2f} km, final {fig10['final_altitude_error_km']:.3f} km, residual "
        f"{fig10['residual_altitude_oscillation_km']:.3f} km over {fig10['duration_s']:.0f} s. "
        "Fig. 11 (25% bulge): residual "
        f"{report['fig11']['residual_altitude_oscillation_km']:.3f} km.",
        "- B_n: the paper's Eq. 15 is close to ours divided by r_cp, i.e. per metre of attachment-point travel "
        "r_p = lambda r_cp rather than per unit lambda; the last four rows compare on that reading.",
        "- Not controllable: "
        + (
            ", ".join(
                f"{u['tether_length_km']:.0f} km / lambda = {u['lambda']:g} with {'+'.join(u['inputs'])}"
                for u in ctrb["uncontrollable"]
            )
            or "none"
        )
        + ". At lambda = 0 the Newtonian plate force (sin^2 of the "
        "angle of attack) has zero slope edge-on, so the plate decouples from the orbit and lambda alone cannot "
        "move it (the paper notes the plate's authority vanishes at lambda = 0).",
        "- Sign convention: our lambda > 0 pitches the probe nose-down with theta_p > 0; our A_n has the paper's "
        "sign pattern while our B_n and K have the opposite overall sign, so the table compares -B_n and -K.",
    ]
    lines += _orbit_markdown(report["orbit"])
    lines += ["", "## Figures", ""]
    lines += [f"- `{name}`" for name in report["figures"]]
    path.write_text("\n".join(lines) + "\n")


def _fmt(value: float | None, spec: str = ".2f") -> str:
    return "-" if value is None else format(value, spec)


def _orbit_markdown(orbit: dict) -> list[str]:
    """The report.md section of the whole-orbit sweep and the quasi-static trim."""
    period = orbit["orbital_period_s"]
    trim = orbit["trim"]
    fold = trim["held_fold"]
    lines = [
        "",
        "## Through the whole orbit",
        "",
        f"The paper's continuous LQR (unchanged) over {orbit['orbits']:g} orbits ({orbit['orbits'] * period:.0f} s) "
        f"with a {100 * orbit['bulge_amplitude']:.0f}% bulge, {len(orbit['apex_phases_rad'])} apex phases "
        f"(the apex's longitude ahead of the start) x starts {orbit['offsets_km']} km. "
        f"'holds': ran to the end within {orbit['hold_tolerance_km']:g} km after {orbit['recovery_s']:.0f} s. "
        "A run stops at a slack tether, a flipped probe or a 40 km error. The paper's Fig. 11 is phase 0.",
        "",
    ]
    for law, summary in orbit["summary"].items():
        worst = summary["worst"]
        what = (
            f"{worst['termination'].replace('_', ' ')} at {worst['termination_time_s']:.0f} s"
            if worst["termination"]
            else f"max error {worst['max_error_after_recovery_km']:.2f} km after the recovery"
        )
        lines.append(
            f"- **{law}**: {summary['hold']} of {summary['runs']} hold (largest error among those that ran to the "
            f"end: {_fmt(summary['max_error_after_recovery_km'])} km); stopped: {summary['reasons'] or 'none'}; "
            f"worst: phase {worst['apex_phase_rad']:.2f} rad from {worst['offset_km']:g} km, {what}. "
            f"Wall time {summary['wall_time_s']:.1f} s for the {summary['runs']} runs."
        )
    lines += [
        "",
        "| thrust law | apex phase (rad) | start (km) | stopped | at (s) | max error after recovery (km) "
        "| residual, last orbit (km) |",
        "|---|---|---|---|---|---|---|",
    ]
    for law, runs in orbit["runs"].items():
        for r in runs:
            lines.append(
                f"| {law} | {r['apex_phase_rad']:.2f} | {r['offset_km']:g} | {r['termination'] or '-'} "
                f"| {_fmt(r['termination_time_s'], '.0f')} | {_fmt(r['max_error_after_recovery_km'])} "
                f"| {_fmt(r['residual_oscillation_km'])} |"
            )
    lines += [
        "",
        "### Quasi-static trim",
        "",
        "The probe held at the equilibrium's R_p, the density scaled by f, the thrust commanded at the "
        "equilibrium's: the (theta_t, theta_p, phidot, lambda) with every generalized acceleration zero, "
        "continued from the equilibrium (f = 1).",
        "",
    ]
    if fold is not None:
        f_star = fold["density_factor"]
        other = [c for c in trim["held_branch_in_lambda"] if c["lambda"] < fold["lambda"]]
        near = min(other, key=lambda c: abs(c["density_factor"] - 1.0), default=None)
        second = (
            f" (at f = {near['density_factor']:.3f} it has lambda = {near['lambda']:.2f}, theta_t "
            f"{near['theta_t_deviation_rad']:+.2f} rad)"
            if near is not None
            else ""
        )
        lines.append(
            f"- Held thrust: the trim exists for f up to **f* = {f_star:.4f}**, where its branch folds (lambda = "
            f"{fold['lambda']:.3f}, theta_t {fold['theta_t_deviation_rad']:+.3f} rad from the equilibrium, phidot "
            f"{100 * fold['phidot_relative_change']:+.2f}%) into a second branch with the tether swung further back "
            f"and lambda smaller{second}. With a {100 * orbit['bulge_amplitude']:.0f}% "
            f"bulge the probe spends {100 * trim['orbit_fraction_above_fold']:.0f}% of every orbit where f > f*."
        )
        for m in trim["held_min_residual_beyond_fold"]:
            lines.append(
                f"  - f = {m['density_factor']:g}: smallest scaled residual over the whole admissible box "
                f"{m['min_residual']:.1e} ({m['n_starts']} least-squares starts; largest component "
                f"{max(m['residuals'], key=lambda k: abs(m['residuals'][k]))}): no trim on any branch."
            )
    tf = trim["bulge_tracking_fold"]
    lines.append(
        "- Bulge-tracking thrust: the trim is not the equilibrium (the drag and the thrust scale with f, the lift "
        "does too but gravity does not, and the tether's torque balance moves), but it exists "
        + ("over the whole sweep." if tf is None else f"up to f = {tf['density_factor']:.4f}.")
    )
    lines += [
        "",
        "| f | held: lambda | held: theta_t - eq (rad) | held: phidot change | tracking: lambda "
        "| tracking: theta_t - eq (rad) | tracking: phidot change |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, f in enumerate(trim["density_factors"]):
        if round(100 * f) % 5:
            continue
        cells = []
        for law in ("held", "bulge_tracking"):
            t = trim[law][i]
            cells += (
                ["none", "-", "-"]
                if t is None
                else [
                    f"{t['lambda']:.3f}",
                    f"{t['theta_t_deviation_rad']:+.3f}",
                    f"{100 * t['phidot_relative_change']:+.2f}%",
                ]
            )
        lines.append(f"| {f:.2f} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (created)")
    parser.add_argument("--orbits", type=float, default=3.0, help="length of the Fig. 10/11 runs, orbits (>= 3)")
    parser.add_argument(
        "--orbit-phases",
        type=int,
        default=8,
        help="bulge apex phases of the whole-orbit sweep, evenly spaced (1-64; default 8)",
    )
    args = parser.parse_args(argv)
    if not (math.isfinite(args.orbits) and args.orbits >= 3.0):
        parser.error(f"--orbits = {args.orbits} must be at least 3 (the residual is taken over the last orbit)")
    if not 1 <= args.orbit_phases <= 64:
        parser.error(f"--orbit-phases = {args.orbit_phases} is outside the allowed range [1, 64]")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    steps = tqdm(total=9, desc="reproduce", unit="step")

    def done(message: str) -> None:
        steps.update(1)
        steps.set_postfix_str(message)
        log.info(message)

    cal = calibrate_probe()
    model = TetherModel().replace(r_cp=cal.r_cp, I_p=cal.I_p)
    done(f"calibrated r_cp = {cal.r_cp:.4f} m, I_p = {cal.I_p:.2f} kg m^2")

    grid = equilibrium_grid(model, [k * 1e3 for k in LENGTHS_KM], LAMBDAS)
    rows = [
        _equilibrium_row(length / 1e3, lam, found)
        for length, (_, found_row) in grid.items()
        for lam, found in zip(LAMBDAS, found_row, strict=True)
    ]
    done(f"{sum(r['converged'] for r in rows)} of {len(rows)} equilibria converged")

    _branch300, row300 = grid[NOMINAL_LENGTH_KM * 1e3]
    eq, _ = row300[LAMBDAS.index(NOMINAL_LAMBDA)]
    lm: LinearModel = linearize(eq)
    ma = modal_analysis(lm.A)
    design = design_lqr(lm)
    loci = {length: _root_locus(grid[length * 1e3][0]) for length in (210, 300)}
    done("linear model, modes, LQR and root loci")

    x0 = eq.x.copy()
    x0[R] += 1e3
    t4 = np.linspace(0.0, FIG4_DURATION_S, 2001)
    sol4 = simulate_ivp(model, x0, eq.u, FIG4_DURATION_S, t_eval=t4, rtol=1e-10)
    lin4 = simulate_linear(lm, x0, FIG4_DURATION_S, None, len(t4))
    done("Fig. 4 open-loop runs")

    period = 2.0 * math.pi / eq.orbital_rate
    duration = args.orbits * period
    x10 = eq.x.copy()
    x10[R] += 10e3
    run10 = simulate_nonlinear(design, x10, duration)
    lin10 = simulate_linear(lm, x10, duration, design.K)
    run11 = simulate_nonlinear(design, x10, duration, plant=model.replace(bulge_amplitude=BULGE))
    _run_csv(out / "fig10_timeseries.csv", run10, lin10)
    _run_csv(out / "fig11_timeseries.csv", run11)
    done("Fig. 10 and 11 closed-loop runs")

    orbit, orbit_figures = _orbit_section(design, args.orbit_phases, out)
    held, tracking = orbit["summary"]["held"], orbit["summary"]["bulge_tracking"]
    done(
        f"whole-orbit sweep: {held['hold']} of {held['runs']} hold with the thrust held, "
        f"{tracking['hold']} of {tracking['runs']} with it tracking the bulge"
    )

    eq_exact = equilibrium_at(model.replace(tether_drag="exact"), NOMINAL_LAMBDA)
    ma_exact = modal_analysis(linearize(eq_exact).A)
    done("exact tether drag comparison")

    figures = [
        "fig03_equilibria.png",
        "fig04_linear_vs_nonlinear.png",
        "fig05_210km_plate_roots.png",
        "fig06_210km_plate_roots_before_transition.png",
        "fig07_210km_nonplate_roots.png",
        "fig08_300km_plate_roots.png",
        "fig09_300km_nonplate_roots.png",
        "fig10_lqr_response.png",
        "fig11_lqr_bulge.png",
        *orbit_figures,
    ]
    _fig_equilibria(grid, out / figures[0])
    _fig4(t4, sol4.y.T, lin4, eq, out / figures[1])
    _fig_loci(loci, out)
    _fig_closed_loop(run10, lin10, eq, "Fig. 10: LQR on lambda, +10 km initial altitude", out / figures[7])
    _fig_closed_loop(run11, None, eq, "Fig. 11: the same with a 25% diurnal bulge", out / figures[8])
    done("figures")

    end = loci[300][-1]  # the branch's lambda = +1 end, past the transition
    plate_after = max(
        abs(complex(*ev)) for ev, lab in zip(end["eigenvalues"], end["mode_labels"], strict=True) if lab == "plate"
    )
    plate_stability = _plate_stability(loci[300])
    unstable210 = [sum(ev[0] > 0 for ev in row["eigenvalues"]) for row in loci[210]]
    transition = {}
    for length, (branch, _) in grid.items():
        key = f"{length / 1e3:.0f}"
        start_eq = branch.transition_start()
        if branch.fold is not None:
            transition[key] = {
                "kind": "fold",
                "lambda": branch.fold.lam,
                "altitude_km": branch.fold.altitude_m / 1e3,
                "return_lambda": branch.return_fold.lam,
                "return_altitude_km": branch.return_fold.altitude_m / 1e3,
            }
        elif start_eq is not None:
            transition[key] = {"kind": "steep", "lambda": start_eq.lam, "altitude_km": start_eq.altitude_m / 1e3}
        else:
            transition[key] = {"kind": "none"}
    converged = [r for r in rows if r["converged"]]
    modes_nominal = {m: [ma.representative(m).real, ma.representative(m).imag] for m in MODES}
    report = {
        "meta": {
            "command": "python -m scripts.reproduce_paper --out " + str(out),
            "git_commit": git_commit(),
            "versions": package_versions(),
            "orbits": args.orbits,
            "orbit_phases": args.orbit_phases,
            "model": {
                "tether_drag": model.options.tether_drag,
                "bulge_amplitude_fig11": BULGE,
                "bulge_apex_longitude_rad": 0.0,
            },
        },
        "calibration": {
            "r_cp_m": cal.r_cp,
            "I_p_kg_m2": cal.I_p,
            "plate_eigenvalue": [cal.plate_eigenvalue.real, cal.plate_eigenvalue.imag],
        },
        "equilibria": rows,
        "nominal": {
            "tether_length_km": NOMINAL_LENGTH_KM,
            "lambda": NOMINAL_LAMBDA,
            **_equilibrium_summary(eq),
            "modes": modes_nominal,
            "A_SI": lm.A.tolist(),
            "B_SI": lm.B.tolist(),
            "A_n": lm.A_n.tolist(),
            "B_n": lm.B_n.tolist(),
            "state_scales": lm.S.tolist(),
            "input_scales": lm.S_u.tolist(),
        },
        "lqr": {
            "Q": list(PAPER_Q),
            "R": PAPER_R,
            "K": design.K.tolist(),
            "K_normalised": design.K_n.tolist(),
            "closed_loop_eigenvalues": _pairs(design.closed_loop_eigenvalues),
        },
        "fig10": altitude_metrics(run10, period),
        "fig10_linear": altitude_metrics(lin10, period),
        "fig11": altitude_metrics(run11, period),
        "transition": transition,
        "root_loci": {str(k): v for k, v in loci.items()},
        "plate_stability_300km": plate_stability,
        "unstable_modes_210km": {"min": int(min(unstable210)), "max": int(max(unstable210))},
        "controllability_summary": {
            "points": len(converged),
            "controllable_points": sum(all(r["controllable"].values()) for r in converged),
            "min_margin": min(min(r["pbh_margin"].values()) for r in converged),
            "uncontrollable": [
                {
                    "tether_length_km": r["tether_length_km"],
                    "lambda": r["lambda"],
                    "inputs": [k for k, ok in r["controllable"].items() if not ok],
                }
                for r in converged
                if not all(r["controllable"].values())
            ],
        },
        "tether_drag_exact": {
            "altitude_km": eq_exact.altitude_m / 1e3,
            "thrust_radial_N": float(eq_exact.u[1]),
            "thrust_along_N": float(eq_exact.u[2]),
            "modes": {m: [ma_exact.representative(m).real, ma_exact.representative(m).imag] for m in MODES},
        },
        "orbit": orbit,
        "figures": figures,
    }
    extra = {
        "libration_ratio": abs(ma.representative("libration")) / eq.orbital_rate,
        "plate_after_transition_magnitude": plate_after,
        "fig11_residual": report["fig11"]["residual_altitude_oscillation_km"],
        "r_cp": cal.r_cp,
    }
    report["libration_frequency_ratio"] = extra["libration_ratio"]
    table = _comparison_rows(report["nominal"], lm.A_n, lm.B_n[:, 0], design.K, extra)
    report["comparison"] = [
        {"quantity": name, "paper": paper, "ours": ours, "relative_difference": _rel(ours, paper)}
        for name, paper, ours in table
    ]
    elapsed = time.time() - start
    report["meta"]["elapsed_s"] = elapsed
    (out / "report.json").write_text(json.dumps(report, indent=1))
    _write_markdown(out / "report.md", report, table, elapsed)
    done(f"report written to {out}")
    steps.close()
    return report


if __name__ == "__main__":
    main()
