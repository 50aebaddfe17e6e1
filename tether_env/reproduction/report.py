"""The reproduction of Biswell & Puig-Suari (1999): equilibria, eigenvalues, controllability, LQR, Fig. 3-13.

:func:`reproduce` computes everything and writes into a folder:

* ``report.json``: every computed number (keys documented in docs/reproduction.md; the ``orbit`` section below);
* ``report.md``: the paper's published numbers beside ours, with relative differences, and the whole-orbit
  section (:mod:`tether_env.reproduction.text`);
* ``fig03_equilibria.png`` ... ``fig11_lqr_bulge.png``: the content of the paper's Fig. 3 to 11
  (:mod:`tether_env.reproduction.figures`);
* ``fig12_orbit_phases.png``: the paper's continuous LQR over two orbits at every apex phase of the bulge, for
  the thrust held (the paper's case) and following the bulge: the error after the recovery, and when a run
  was lost;
* ``fig13_orbit_mechanism.png``: why the held thrust loses the probe: one failing run (apex pi/2, +10 km)
  beside the same run with bulge-tracking thrust (altitude error, lambda, tether angle, tension, energy
  rate, thrust and drag power), and the quasi-static trim lambda(f), theta_t(f) with the region where no
  held-thrust trim exists;
* ``fig10_timeseries.csv`` and ``fig11_timeseries.csv``: the closed-loop runs.

``orbits`` is the length of the Fig. 10/11 runs (>= 3), ``orbit_phases`` the number of apex phases of the
whole-orbit sweep (default 8). ``report.json`` records the time it took (``meta.elapsed_s``, and the whole-orbit
sweep's in ``orbit.sweep_wall_time_s``); docs/reproduction.md gives it on the project's machine.

``report.json["orbit"]`` (:mod:`tether_env.reproduction.orbit`; NaN written as null):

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

import csv
import json
import logging
import math
import time
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from tqdm import tqdm

from tether_env.analysis.calibration import PAPER_PLATE_EIGENVALUE, calibrate_probe
from tether_env.analysis.equilibrium import Branch, Equilibrium, equilibrium_at, equilibrium_grid
from tether_env.analysis.flexible import (
    FlexibleEquilibrium,
    flexible_equilibrium,
    flexible_jacobian,
    flexible_modes,
    flexible_plate_mode,
)
from tether_env.analysis.linearize import linearize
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
from tether_env.analysis.modes import MODES, ModalAnalysis, controllability, modal_analysis
from tether_env.analysis.timing import RECOVERY_S, orbital_period_s
from tether_env.physics.model import simulate_ivp
from tether_env.physics.params import FlexibleTetherParams, TetherModel
from tether_env.physics.state import THETA_P, THETA_T, R
from tether_env.physics.thrust import OPEN_LOOP_THRUST_LAWS, ThrustLaw
from tether_env.provenance import git_commit, package_versions
from tether_env.reproduction.figures import (
    fig_closed_loop,
    fig_equilibria,
    fig_flexible_shapes,
    fig_loci,
    fig_open_loop,
    fig_orbit_mechanism,
    fig_orbit_phases,
)
from tether_env.reproduction.orbit import (
    HOLD_TOLERANCE_KM,
    evenly_spaced_phases,
    min_trim_residual,
    orbit_plant,
    orbit_run,
    phase_sweep,
    run_diagnostics,
    sweep_summary,
    trim_fold,
    trim_lambda_curve,
    trim_sweep,
)
from tether_env.reproduction.text import relative_difference, report_markdown

log = logging.getLogger(__name__)

LENGTHS_KM = (180, 210, 240, 270, 300)
LAMBDAS = tuple(round(-1.0 + 0.05 * i, 2) for i in range(41))
NOMINAL_LENGTH_KM = 300
NOMINAL_LAMBDA = 0.5
BULGE = 0.25
FIG4_DURATION_S = 1200.0
MIN_ORBITS = 3.0  # the residual of Fig. 10/11 is taken over the last orbit, after the recovery
MAX_ORBIT_PHASES = 64

# Published numbers (the paper; docs/reproduction.md sets ours beside them), 300 km and lambda = 0.5.
PAPER = MappingProxyType(
    {
        "altitude_km": 75.0,
        "thrust_radial_N": 212.0,
        "thrust_along_N": 374.0,
        "orbital_rate_rad_s": 9.5e-4,
        "eigenvalues": MappingProxyType(
            {
                "plate": PAPER_PLATE_EIGENVALUE,
                "radial": 2.51e-3 + 0j,
                "orbital_rate_coupling": -1.36e-3 + 5.61e-3j,
                "libration": -2.50e-4 + 1.57e-3j,
            }
        ),
        "K": (8.4e-4, -8.30, -4.36, 0.13, 1.1e5, 2.6e3, -3.3e2),
        "plate_after_transition": 0.34,
    }
)
# Eq. 14 rows 4-7 and Eq. 15 rows 4-7 (rows 1-3 are the kinematics; row 3's extra entry is an OCR error).
PAPER_A_N_ROWS = MappingProxyType(
    {
        3: (-4.7e-2, -1.1e-4, 8.6e-4, 8.3e-4, 2.2e-3, 1.5e-5, -3.5e-4),
        4: (1.9e-2, 3.8e-4, 1.6e-3, 3.0e-4, -8.0e-5, 2.7e-6, 1.0e-10),
        5: (3.7e-2, -8.1e-3, -3.2e-2, -4.0e-2, 7.6e-4, 1.1e-3, -2.1e-8),
        6: (1.5e5, -5.9e2, -5.2e3, -6.2e3, -5.2e2, 2.3e2, -1.2e-3),
    }
)
PAPER_B_N = (0.0, 0.0, 0.0, 7.6e-5, 6.5e-5, -1.1e-3, -2.4e2)


def _pairs(values: np.ndarray) -> list[list[float]]:
    """Complex numbers as [real, imag] pairs."""
    return [[float(v.real), float(v.imag)] for v in values]


def equilibrium_summary(eq: Equilibrium) -> dict[str, float]:
    """Altitude (km), thrust (N), orbital rate (rad/s) and the two angles (rad) of an equilibrium."""
    return {
        "altitude_km": eq.altitude_m / 1e3,
        "thrust_radial_N": float(eq.u[1]),
        "thrust_along_N": float(eq.u[2]),
        "orbital_rate_rad_s": eq.orbital_rate,
        "theta_t_rad": float(eq.x[THETA_T]),
        "theta_p_rad": float(eq.x[THETA_P]),
    }


def equilibrium_row(length_km: float, lam: float, found: tuple[Equilibrium, str] | None) -> dict[str, Any]:
    """One row of ``report.json["equilibria"]``: the equilibrium, its modes and controllability (or not converged)."""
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
        **equilibrium_summary(eq),
        "eigenvalues": _pairs(ma.eigenvalues),
        "mode_labels": list(ma.labels),
        "controllable": {k: v["controllable"] for k, v in ctrb.items()},
        "pbh_margin": {k: v["margin"] for k, v in ctrb.items()},
    }


def root_locus(branch: Branch) -> list[dict[str, Any]]:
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


def plate_stability(locus: list[dict[str, Any]]) -> dict[str, float]:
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


def write_run_csv(path: Path, run: ClosedLoopRun, linear: ClosedLoopRun | None = None) -> None:
    """A closed-loop run as CSV (time, altitude error, angles, lambda; the linear run's error interpolated)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        header = ["t_s", "altitude_error_km", "theta_t_rad", "theta_p_rad", "lambda"]
        w.writerow(header + (["linear_altitude_error_km"] if linear is not None else []))
        for i, t in enumerate(run.t):
            row = [t, run.altitude_error_m[i] / 1e3, run.x[i, THETA_T], run.x[i, THETA_P], run.lam[i]]
            if linear is not None:
                row.append(float(np.interp(t, linear.t, linear.altitude_error_m)) / 1e3)
            w.writerow([f"{v:.9g}" for v in row])


ORBIT_RUN_ORBITS = 2.0
ORBIT_OFFSETS_M = (0.0, 10e3)
MECHANISM_PHASE_RAD = 0.5 * math.pi  # the failing held-thrust case shown in Fig. 13, from +10 km
MECHANISM_OFFSET_M = 10e3
TRIM_FACTORS = tuple(round(0.6 + 0.01 * i, 2) for i in range(81))
TRIM_RESIDUAL_FACTORS = (1.077, 1.1, 1.2, 1.3, 1.4)


def json_safe(value: Any) -> Any:
    """NaN and infinities as None, recursively (report.json stays standard JSON in this section)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def orbit_section(design: LQRDesign, n_phases: int, out: Path) -> tuple[dict[str, Any], list[str]]:
    """The whole-orbit sweep, the mechanism case, the quasi-static trims, Fig. 12 and Fig. 13."""
    eq = design.linear_model.equilibrium
    period = orbital_period_s(eq)
    phases = evenly_spaced_phases(n_phases)
    start = time.perf_counter()
    sweeps = {
        law: phase_sweep(design, phases, ORBIT_OFFSETS_M, law, BULGE, ORBIT_RUN_ORBITS) for law in OPEN_LOOP_THRUST_LAWS
    }
    sweep_s = time.perf_counter() - start
    cases = {
        law: orbit_run(design, MECHANISM_PHASE_RAD, MECHANISM_OFFSET_M, law, BULGE, ORBIT_RUN_ORBITS)
        for law in OPEN_LOOP_THRUST_LAWS
    }
    diagnostics = {
        law: run_diagnostics(case.run, design, orbit_plant(eq.model, law, MECHANISM_PHASE_RAD, BULGE))
        for law, case in cases.items()
    }
    trims = {law: trim_sweep(eq, TRIM_FACTORS, law) for law in OPEN_LOOP_THRUST_LAWS}
    fold = trim_fold(eq, ThrustLaw.HELD)
    lambdas = [round(-1.0 + 0.01 * i, 2) for i in range(201)]
    curve = [c for c in trim_lambda_curve(eq, lambdas, ThrustLaw.HELD) if c is not None]
    beyond = [
        min_trim_residual(eq, f, ThrustLaw.HELD)
        for f in TRIM_RESIDUAL_FACTORS
        if fold is None or f > fold.density_factor
    ]
    tracking_fold = trim_fold(eq, ThrustLaw.BULGE_TRACKING)
    f_star = fold.density_factor if fold is not None else math.inf
    above = math.acos(min(1.0, (f_star - 1.0) / BULGE)) / math.pi if math.isfinite(f_star) else 0.0
    figures = ["fig12_orbit_phases.png", "fig13_orbit_mechanism.png"]
    fig_orbit_phases(sweeps, period, ORBIT_RUN_ORBITS, BULGE, out / figures[0])
    fig_orbit_mechanism(cases, diagnostics, eq, TRIM_FACTORS, trims, curve, fold, BULGE, out / figures[1])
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
            **{law: [t.as_dict() if t is not None else None for t in trims[law]] for law in OPEN_LOOP_THRUST_LAWS},
            "held_fold": fold.as_dict() if fold is not None else None,
            "bulge_tracking_fold": tracking_fold.as_dict() if tracking_fold is not None else None,
            "held_branch_in_lambda": [c.as_dict() for c in curve],
            "held_min_residual_beyond_fold": beyond,
            "orbit_fraction_above_fold": above,
        },
    }
    return json_safe(section), figures


def comparison_rows(
    nominal: Mapping[str, Any], a_n: np.ndarray, b_n: np.ndarray, lqr_K: np.ndarray, extra: Mapping[str, float]
) -> list[tuple[str, float | str, float]]:
    """(quantity, the paper's value, ours) for every published number: ``nominal`` is ``report.json["nominal"]``,
    ``a_n`` and ``b_n`` the normalised model, ``lqr_K`` the SI gain, ``extra`` the derived numbers
    (``libration_ratio``, ``plate_after_transition_magnitude``, ``fig11_residual``, ``r_cp``)."""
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


#: The flexible tethers the report compares with the rod: Kevlar 49 (the default), PBO, and a string too stiff
#: to stretch (docs/flexible.md).
FLEXIBLE_TETHERS = MappingProxyType(
    {
        "Kevlar 49, EA = 24 kN": FlexibleTetherParams(EA=24e3, n_segments=30, damping_time_s=0.0),
        "PBO, EA = 53 kN": FlexibleTetherParams(EA=53e3, n_segments=30, damping_time_s=0.0),
        "inextensible, EA = 1e8 N": FlexibleTetherParams(EA=1e8, n_segments=30, damping_time_s=0.0),
    }
)
FLEXIBLE_LENGTHS_KM = (250, 275, 300, 325)


def _flexible_row(eq: FlexibleEquilibrium) -> dict[str, Any]:
    jacobian = flexible_jacobian(eq)
    modes = flexible_modes(eq, jacobian)
    plate = flexible_plate_mode(eq, jacobian)
    strings = sorted({round(abs(m.imag), 6) for m in modes if 8e-3 < abs(m.imag) < 1.0})  # above the orbit's
    return {
        "altitude_km": eq.altitude_m / 1e3,
        "thrust_N": [float(v) for v in eq.thrust],
        "tension_probe_N": float(eq.tensions[0]),
        "tension_max_N": float(eq.tensions.max()),
        "tension_margin": eq.tension_margin,
        "bow_km": eq.bow_m / 1e3,
        "departure_angle_rad": eq.departure_angle,
        "chord_angle_rad": float(eq.rigid_state[THETA_T]),
        "plate_mode": [float(plate.real), float(plate.imag)],
        "string_modes_rad_s": strings[:4],
        "unstable_modes": int(np.sum(modes.real > 1e-7)),
        "largest_growth_rate": float(modes.real.max()),
    }


def flexible_section(model: TetherModel, out: Path) -> tuple[dict[str, Any], list[str]]:
    """The rod against the flexible tethers of :data:`FLEXIBLE_TETHERS` at the paper's point (300 km, lambda =
    0.5) and Kevlar's over :data:`FLEXIBLE_LENGTHS_KM`: equilibria, thrust, tension, bow and modes; the figure
    of their shapes. ``(section, figures)``."""
    rigid = equilibrium_at(model, NOMINAL_LAMBDA)
    rigid_exact = equilibrium_at(model.replace(tether_drag="exact"), NOMINAL_LAMBDA)
    equilibria = {
        name: flexible_equilibrium(model, tether, NOMINAL_LAMBDA) for name, tether in FLEXIBLE_TETHERS.items()
    }
    kevlar = next(iter(FLEXIBLE_TETHERS.values()))
    lengths = {}
    for km in FLEXIBLE_LENGTHS_KM:
        at = model.replace(l_t=km * 1e3)
        flex = flexible_equilibrium(at, kevlar, NOMINAL_LAMBDA)
        lengths[str(km)] = {
            "rigid_altitude_km": flex.rigid.altitude_m / 1e3,
            "flexible_altitude_km": flex.altitude_m / 1e3,
            "rigid_thrust_N": [float(v) for v in flex.rigid.u[1:]],
            "flexible_thrust_N": [float(v) for v in flex.thrust],
            "bow_km": flex.bow_m / 1e3,
        }
    rod = {
        "altitude_km": rigid.altitude_m / 1e3,
        "thrust_N": [float(v) for v in rigid.u[1:]],
        "exact_drag_altitude_km": rigid_exact.altitude_m / 1e3,
        "exact_drag_thrust_N": [float(v) for v in rigid_exact.u[1:]],
        "theta_t_rad": float(rigid.x[THETA_T]),
        "plate_mode": list(_modes(modal_analysis(linearize(rigid).A))["plate"]),
    }
    figure = "flexible_shapes.png"
    fig_flexible_shapes(rigid, equilibria, out / figure)
    section = {
        "rod": rod,
        "tethers": {name: _flexible_row(eq) for name, eq in equilibria.items()},
        "lengths": lengths,
        "segments": kevlar.n_segments,
        "bottom_segment_m": kevlar.bottom_segment_m,
    }
    return section, [figure]


def check_options(orbits: float, orbit_phases: int, names: tuple[str, str] = ("orbits", "orbit_phases")) -> None:
    """A ValueError unless ``orbits`` >= 3 (the residual is taken over the last orbit) and ``orbit_phases`` is an
    integer in [1, 64]; the message calls them ``names`` (a command's flags)."""
    if not (math.isfinite(orbits) and orbits >= MIN_ORBITS):
        raise ValueError(
            f"{names[0]} = {orbits} must be at least {MIN_ORBITS:g} (the residual is taken over the last orbit)"
        )
    if isinstance(orbit_phases, bool) or not isinstance(orbit_phases, int) or not 1 <= orbit_phases <= MAX_ORBIT_PHASES:
        raise ValueError(f"{names[1]} = {orbit_phases!r} is outside the allowed range [1, {MAX_ORBIT_PHASES}]")


def _modes(ma: ModalAnalysis) -> dict[str, list[float]]:
    """The representative eigenvalue of every mode, as [real, imag]."""
    return {m: [ma.representative(m).real, ma.representative(m).imag] for m in MODES}


def _transitions(grid: Mapping[float, tuple[Branch, list]]) -> dict[str, dict[str, Any]]:
    """Per tether length (km, as text): the fold of the low branch, or its steepest point, or none."""
    transition: dict[str, dict[str, Any]] = {}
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
    return transition


def _controllability_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """How many converged equilibria are controllable, the smallest PBH margin, and those that are not."""
    converged = [r for r in rows if r["converged"]]
    return {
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
    }


def reproduce(
    out: str | Path, orbits: float = 3.0, orbit_phases: int = 8, command: str = "", progress: bool = True
) -> dict[str, Any]:
    """Compute the reproduction and write its files into ``out`` (created; files of the same names replaced).

    Parameters
    ----------
    out
        The output folder.
    orbits
        Length of the Fig. 10/11 runs, orbits (>= 3).
    orbit_phases
        Bulge apex phases of the whole-orbit sweep, evenly spaced (1-64).
    command
        The command line, for ``report.json`` and ``report.md``.
    progress
        Show a progress bar of the steps.

    Returns
    -------
    dict[str, Any]
        The report (``report.json``'s content).

    Raises
    ------
    ValueError
        If ``orbits`` < 3 or ``orbit_phases`` is not an integer in [1, 64] (:func:`check_options`).
    """
    check_options(orbits, orbit_phases)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    command = command or f"tether_env.reproduction.report.reproduce({str(out)!r}, {orbits:g}, {orbit_phases})"
    start = time.time()
    steps = tqdm(total=10, desc="reproduce", unit="step", disable=not progress)

    def done(message: str) -> None:
        steps.update(1)
        steps.set_postfix_str(message)
        log.info(message)

    cal = calibrate_probe()
    model = TetherModel().replace(r_cp=cal.r_cp, I_p=cal.I_p)
    done(f"calibrated r_cp = {cal.r_cp:.4f} m, I_p = {cal.I_p:.2f} kg m^2")

    grid = equilibrium_grid(model, [k * 1e3 for k in LENGTHS_KM], LAMBDAS)
    rows = [
        equilibrium_row(length / 1e3, lam, found)
        for length, (_, found_row) in grid.items()
        for lam, found in zip(LAMBDAS, found_row, strict=True)
    ]
    done(f"{sum(r['converged'] for r in rows)} of {len(rows)} equilibria converged")

    eq, _ = grid[NOMINAL_LENGTH_KM * 1e3][1][LAMBDAS.index(NOMINAL_LAMBDA)]
    lm = linearize(eq)
    ma = modal_analysis(lm.A)
    design = design_lqr(lm)
    loci = {length: root_locus(grid[length * 1e3][0]) for length in (210, 300)}
    done("linear model, modes, LQR and root loci")

    x0 = eq.x.copy()
    x0[R] += 1e3
    t4 = np.linspace(0.0, FIG4_DURATION_S, 2001)
    sol4 = simulate_ivp(model, x0, eq.u, FIG4_DURATION_S, t_eval=t4, rtol=1e-10)
    lin4 = simulate_linear(lm, x0, FIG4_DURATION_S, None, len(t4))
    done("Fig. 4 open-loop runs")

    period = orbital_period_s(eq)
    duration = orbits * period
    x10 = eq.x.copy()
    x10[R] += 10e3
    run10 = simulate_nonlinear(design, x10, duration)
    lin10 = simulate_linear(lm, x10, duration, design.K)
    run11 = simulate_nonlinear(design, x10, duration, plant=model.replace(bulge_amplitude=BULGE))
    write_run_csv(out / "fig10_timeseries.csv", run10, lin10)
    write_run_csv(out / "fig11_timeseries.csv", run11)
    done("Fig. 10 and 11 closed-loop runs")

    orbit, orbit_figures = orbit_section(design, orbit_phases, out)
    held, tracking = orbit["summary"][ThrustLaw.HELD], orbit["summary"][ThrustLaw.BULGE_TRACKING]
    done(
        f"whole-orbit sweep: {held['hold']} of {held['runs']} hold with the thrust held, "
        f"{tracking['hold']} of {tracking['runs']} with it tracking the bulge"
    )

    eq_exact = equilibrium_at(model.replace(tether_drag="exact"), NOMINAL_LAMBDA)
    ma_exact = modal_analysis(linearize(eq_exact).A)
    done("exact tether drag comparison")

    flexible, flexible_figures = flexible_section(model, out)
    done("the flexible tether's equilibria and modes")

    figures = ["fig03_equilibria.png", "fig04_linear_vs_nonlinear.png"]
    fig_equilibria(grid, out / figures[0])
    fig_open_loop(t4, sol4.y.T, lin4, eq, out / figures[1])
    figures += fig_loci(loci, out)
    figures += ["fig10_lqr_response.png", "fig11_lqr_bulge.png"]
    fig_closed_loop(run10, lin10, eq, "Fig. 10: LQR on lambda, +10 km initial altitude", out / figures[-2])
    fig_closed_loop(run11, None, eq, "Fig. 11: the same with a 25% diurnal bulge", out / figures[-1])
    figures += orbit_figures + flexible_figures
    done("figures")

    end = loci[300][-1]  # the branch's lambda = +1 end, past the transition
    plate_after = max(
        abs(complex(*ev)) for ev, lab in zip(end["eigenvalues"], end["mode_labels"], strict=True) if lab == "plate"
    )
    unstable210 = [sum(ev[0] > 0 for ev in row["eigenvalues"]) for row in loci[210]]
    report = {
        "meta": {
            "command": command,
            "git_commit": git_commit(),
            "versions": package_versions(),
            "orbits": orbits,
            "orbit_phases": orbit_phases,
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
            **equilibrium_summary(eq),
            "modes": _modes(ma),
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
        "transition": _transitions(grid),
        "root_loci": {str(k): v for k, v in loci.items()},
        "plate_stability_300km": plate_stability(loci[300]),
        "unstable_modes_210km": {"min": int(min(unstable210)), "max": int(max(unstable210))},
        "controllability_summary": _controllability_summary(rows),
        "tether_drag_exact": {
            "altitude_km": eq_exact.altitude_m / 1e3,
            "thrust_radial_N": float(eq_exact.u[1]),
            "thrust_along_N": float(eq_exact.u[2]),
            "modes": _modes(ma_exact),
        },
        "orbit": orbit,
        "flexible": flexible,
        "figures": figures,
    }
    extra = {
        "libration_ratio": abs(ma.representative("libration")) / eq.orbital_rate,
        "plate_after_transition_magnitude": plate_after,
        "fig11_residual": report["fig11"]["residual_altitude_oscillation_km"],
        "r_cp": cal.r_cp,
    }
    report["libration_frequency_ratio"] = extra["libration_ratio"]
    table = comparison_rows(report["nominal"], lm.A_n, lm.B_n[:, 0], design.K, extra)
    report["comparison"] = [
        {"quantity": name, "paper": paper, "ours": ours, "relative_difference": relative_difference(ours, paper)}
        for name, paper, ours in table
    ]
    report["meta"]["elapsed_s"] = time.time() - start
    (out / "report.json").write_text(json.dumps(report, indent=1))
    (out / "report.md").write_text(report_markdown(report, table))
    done(f"report written to {out}")
    steps.close()
    return report
