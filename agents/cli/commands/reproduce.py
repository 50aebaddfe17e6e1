"""Reproduce Biswell & Puig-Suari (1999): equilibria, eigenvalues, controllability, LQR, Fig. 3-13.

    atmotether reproduce --out reproduction        (or: python -m scripts.reproduce_paper ...)

writes into ``--out``: ``report.json`` (every computed number), ``report.md`` (the paper's published numbers
beside ours, with relative differences, and the whole-orbit section), ``fig03_equilibria.png`` ...
``fig13_orbit_mechanism.png`` (the content of the paper's Fig. 3 to 11, the whole-orbit sweep and its
mechanism), and ``fig10_timeseries.csv``, ``fig11_timeseries.csv`` (the closed-loop runs); the contents are
described in :mod:`tether_env.reproduction.report`. ``--orbits`` is the length of the Fig. 10/11 runs (3 to 100
orbits of about 1.8 h each), ``--orbit-phases N`` the number of apex phases of the whole-orbit sweep (1 to
64); docs/reproduction.md gives the time it takes. A non-empty ``--out`` is refused unless ``--overwrite`` is
given.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from agents.cli.common import add_output_arguments, prepare_output_folder
from agents.errors import UserError

#: The longest Fig. 10/11 runs ``--orbits`` asks for: each orbit is about 1.8 h of flight, simulated three times
#: (the nonlinear runs with and without the bulge, the linear one), and the figures show the whole run.
MAX_ORBITS = 100


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``reproduce``."""
    add_output_arguments(parser, Path("reproduction"), "the report and the figures")
    parser.add_argument(
        "--orbits", type=float, default=3.0, help=f"length of the Fig. 10/11 runs, orbits, from 3 to {MAX_ORBITS}"
    )
    parser.add_argument(
        "--orbit-phases",
        type=int,
        default=8,
        help="bulge apex phases of the whole-orbit sweep, evenly spaced, from 1 to 64",
    )


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Reproduce into ``--out``; the report (``report.json``)."""
    from tether_env.reproduction.report import check_options, reproduce

    try:
        check_options(args.orbits, args.orbit_phases, names=("--orbits", "--orbit-phases"))
    except ValueError as err:
        raise UserError(str(err)) from None
    if args.orbits > MAX_ORBITS:  # check_options has no upper bound: 1e9 orbits would run for years
        raise UserError(
            f"--orbits = {args.orbits:g} must be at most {MAX_ORBITS} (each orbit is about 1.8 h of flight, "
            f"simulated three times): the allowed range is [3, {MAX_ORBITS}]"
        )
    prepare_output_folder(args.out, args.overwrite)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    return reproduce(args.out, args.orbits, args.orbit_phases, command)
