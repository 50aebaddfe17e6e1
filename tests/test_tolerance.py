"""Tolerance curves (agents.workbench.tolerance, atmotether tolerance): the grids' validation, paired and stable
episodes, a plant error that reaches the plant, the stress split's bins, the steady states against the held-thrust
fold, and the command's help and files. Every episode here is a few seconds long."""

import csv
import dataclasses
import json
import math
import re

import numpy as np
import pytest

from agents.cli import main as cli
from agents.cli.commands import tolerance as command
from agents.cli.common import command_parser
from agents.errors import UserError
from agents.workbench import tolerance
from agents.workbench.suites import suite_episodes
from tests.helpers import record_commit_order

SHORT = 20.0  # s: 40 control steps


def _grid(name, *values):
    return dataclasses.replace(tolerance.TOLERANCE_GRIDS[name], values=values)


# ------------------------------------------------------------------------------------------ the grids


@pytest.mark.parametrize(
    ("name", "values", "message"),
    [
        ("density_scale", (0.1, 1.0), r"density_scale value = 0.1 is outside the allowed range \[0.25, 4\]"),
        ("bulge_amplitude", (0.0, 0.95), r"bulge_amplitude value = 0.95 is outside the allowed range \[0, 0.9\]"),
        ("r_cp_scale", (0.4,), r"r_cp_scale value = 0.4 is outside the allowed range \[0.5, 2\]"),
        ("I_p_scale", (1.0, math.nan), r"I_p_scale value = nan"),
        ("density_scale", (1.0, 0.9), r"density_scale: values = \[1.0, 0.9\] must be strictly increasing"),
        ("density_scale", (), r"density_scale: values = \(\) must be a non-empty list"),
    ],
)
def test_a_bad_grid_names_the_parameter_the_value_and_the_range(name, values, message):
    with pytest.raises(ValueError, match=message):
        _grid(name, *values)


def test_a_grid_checks_its_target_and_nominal():
    grid = tolerance.TOLERANCE_GRIDS["density_scale"]
    with pytest.raises(ValueError, match=r"density_scale: target = 'kwarg' is not one of"):
        dataclasses.replace(grid, target="kwarg")
    with pytest.raises(ValueError, match=r"density_scale nominal = 9.0 is outside the allowed range \[0.25, 4\]"):
        dataclasses.replace(grid, nominal=9.0)
    with pytest.raises(UserError, match=r"parameter = 'pressure' is not one of \('density_scale'"):
        tolerance.tolerance_grid("pressure")


def test_the_registered_grids_are_the_issues_and_map_where_they_say():
    grids = tolerance.TOLERANCE_GRIDS
    assert tolerance.DEFAULT_PARAMETERS == ("density_scale", "bulge_amplitude", "r_cp_scale", "I_p_scale")
    assert command.PARAMETERS == tuple(grids) and command.DEFAULT_PARAMETERS == ",".join(tolerance.DEFAULT_PARAMETERS)
    assert (grids["density_scale"].values[0], grids["density_scale"].values[-1]) == (0.5, 1.5)
    assert (grids["bulge_amplitude"].values[0], grids["bulge_amplitude"].values[-1]) == (0.0, 0.6)
    for name in ("r_cp_scale", "I_p_scale"):
        assert (grids[name].values[0], grids[name].values[-1]) == (0.7, 1.3)
    assert grids["density_scale"].options(1.2) == {"plant_overrides": {"density_scale": 1.2}}
    assert grids["bulge_amplitude"].env_kwargs(0.4) == {"bulge_amplitude": 0.4}  # the agents are built for it
    assert grids["bulge_amplitude"].options(0.4) == {}
    assert grids["bulge_amplitude_unmodelled"].options(0.4) == {"bulge_amplitude": 0.4}
    r_cp = grids["r_cp_scale"]
    assert r_cp.options(1.1) == {"plant_overrides": {"r_cp": pytest.approx(1.1 * r_cp.unit)}}


# ------------------------------------------------------------------------------------------ the episodes


def test_a_points_episodes_are_stable_and_its_own():
    grid = tolerance.TOLERANCE_GRIDS["density_scale"]
    a = tolerance.point_episodes(grid, 1.2, 4, seed=3)
    assert a == tolerance.point_episodes(grid, 1.2, 4, seed=3)
    held = tolerance.point_episodes(grid, 1.2, 4, seed=3, thrust_law="held", first_index=10)
    assert [(s.seed, s.options) for s in held] == [(s.seed, s.options) for s in a]  # the laws are paired
    assert [s.index for s in held] == [10, 11, 12, 13] and held[0].env_kwargs["thrust_law"] == "held"
    others = [tolerance.point_episodes(grid, 1.1, 4, seed=3), tolerance.point_episodes(grid, 1.2, 4, seed=4)]
    for other in others:
        assert not {s.seed for s in other} & {s.seed for s in a}
    phases = sorted(s.options["bulge_apex_longitude_rad"] for s in a)
    assert [int(phi // (math.pi / 2)) for phi in phases] == [0, 1, 2, 3]  # one phase in each quarter
    # A point's episodes do not depend on the rest of the grid.
    plan = tolerance.plan_tolerance(["lqr"], [_grid("density_scale", 0.9, 1.2)], ["bulge_tracking"], 4, seed=3)
    assert [(s.seed, s.options) for s in plan.cases[1].specs] == [(s.seed, s.options) for s in a]


def test_two_agents_run_the_same_episodes():
    plan = tolerance.plan_tolerance(
        ["lqr", "trim"], [_grid("r_cp_scale", 0.8, 1.2)], ["bulge_tracking", "held"], 3, episode_duration_s=SHORT
    )
    result = tolerance.run_tolerance(plan, progress=False)
    assert len(result.episodes) == 2 * 2 * 2 * 3 and len(result.rows) == 2 * 2 * 2
    lqr = {e.episode: e for e in result.episodes if e.agent == "lqr"}
    trim = {e.episode: e for e in result.episodes if e.agent == "trim"}
    assert lqr.keys() == trim.keys() == {s.index for s in plan.specs}
    for index, e in lqr.items():
        other = trim[index]
        assert (e.seed, e.bulge_apex_longitude_rad, e.initial_altitude_error_km) == (
            other.seed,
            other.bulge_apex_longitude_rad,
            other.initial_altitude_error_km,
        )
    assert [r["agent"] for r in result.rows[:2]] == ["lqr", "trim"]
    assert all(r["n"] == 3 and 0 <= r["success_rate"] <= 1 for r in result.rows)


@pytest.mark.parametrize("name", tolerance.DEFAULT_PARAMETERS)
def test_a_plant_error_reaches_the_plant(name):
    """The same seed and bulge phase at the two ends of a grid: the LQR's episode differs."""
    grid = tolerance.TOLERANCE_GRIDS[name]
    low, high = grid.values[0], grid.values[-1]
    base = tolerance.point_episodes(grid, low, 1, thrust_law="held", env_kwargs={"episode_duration_s": SHORT})[0]
    base = dataclasses.replace(base, record=True)
    other = dataclasses.replace(
        base,
        index=1,
        env_kwargs={**base.env_kwargs, **grid.env_kwargs(high)},
        options={**base.options, **grid.options(high)},
    )
    a, b = tolerance.run_specs(["lqr"], [base, other], progress=False)
    assert a.seed == b.seed and a.initial_altitude_error_km == b.initial_altitude_error_km
    attitude = np.abs(np.subtract(a.series["theta_p_deg"], b.series["theta_p_deg"]))
    assert attitude.max() > 0.01, name  # deg


# ------------------------------------------------------------------------------------------ the stress split


def test_the_stress_split_counts_every_episode_once_per_factor():
    specs = [tolerance.with_env_kwargs(s, {"episode_duration_s": SHORT}) for s in suite_episodes("stress", 0, 12)]
    episodes = tolerance.run_specs(["lqr"], specs, progress=False)
    rows = tolerance.stress_split(specs, episodes)
    assert {r["factor"] for r in rows} == set(tolerance.STRESS_FACTORS)
    for name, factor in tolerance.STRESS_FACTORS.items():
        mine = [r for r in rows if r["factor"] == name]
        assert len(mine) == len(factor.edges) - 1
        assert sum(r["n"] for r in mine) == 12 and sum(r["successes"] for r in mine) == sum(e.success for e in episodes)
    density = [r for r in rows if r["factor"] == "density_scale"]
    for r in density:
        inside = [s for s in specs if r["low"] <= s.options["plant_overrides"]["density_scale"] < r["high"]]
        assert r["n"] == len(inside)
    table = tolerance.stress_episode_rows(specs, episodes)
    assert [r["episode"] for r in table] == [s.index for s in specs]
    assert [r["density_scale"] for r in table] == [s.options["plant_overrides"]["density_scale"] for s in specs]
    assert [r["initial_offset_km"] for r in table] == [e.initial_altitude_error_km for e in episodes]
    with pytest.raises(ValueError, match="is not one of the specs' episodes"):
        tolerance.stress_split(suite_episodes("stress", 1, 12), episodes)  # another seed's episodes
    factor = tolerance.STRESS_FACTORS["density_scale"]
    assert factor.bin_of(0.7) == 0 and factor.bin_of(1.3) == len(factor.edges) - 2
    with pytest.raises(ValueError, match=r"density_scale value = 1.4 is outside the allowed range \[0.7, 1.3\]"):
        factor.bin_of(1.4)


# ------------------------------------------------------------------------------------------ steady states


def test_the_held_steady_state_ends_at_the_fold():
    """Without a bulge both laws apply the same thrust, and the trim at the equilibrium's altitude exists up to the
    held-thrust fold f* = 1.0762 (docs/orbit.md)."""
    rows = tolerance.steady_states([1.05, 1.1], ["held", "bulge_tracking"], bulge_amplitude=0.0, n_phases=1)
    exists = {(r["density_scale"], r["thrust_law"]): r["exists_at_mean_density"] for r in rows}
    assert exists == {
        (1.05, "held"): True,
        (1.05, "bulge_tracking"): True,
        (1.1, "held"): False,
        (1.1, "bulge_tracking"): False,
    }
    assert [r["orbit_fraction"] for r in rows] == [1.0, 1.0, 0.0, 0.0]
    assert 0.3 < rows[0]["mean_density_lambda"] < 0.5  # lambda falls from 0.5 as the drag grows


# ------------------------------------------------------------------------------------------ the command


def test_the_help_shows_the_defaults():
    text = " ".join(command_parser(command).format_help().split())
    for shown in (
        "(default: lqr)",
        "(default: 8)",
        "(default: density_scale,bulge_amplitude,r_cp_scale,I_p_scale)",
        "(default: bulge_tracking,held,station_keeping)",
        "(default: 0)",
        "(default: 100)",
        "(default: the environment's, 1500 s",
        "(default: tolerance)",
    ):
        assert shown in text, shown


def test_the_command_writes_its_files(tmp_path, monkeypatch, capsys):
    events = record_commit_order(monkeypatch, tolerance, "run_tolerance")
    out = tmp_path / "tol"
    argv = ["tolerance", "--agents", "lqr", "--episodes", "2", "--parameters", "I_p_scale", "--thrust-laws", "held"]
    argv += ["--episode-duration-s", str(SHORT), "--stress-episodes", "3", "--workers", "1", "--out", str(out)]
    cli.main(argv)
    run = json.loads((out / "run.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == sorted(run["files"])
    assert events[:2] == ["commit", "work"] and run["git_commit"] == "commit 1"  # the code the episodes ran
    written = {
        "tolerance.csv",
        "tolerance.json",
        "tolerance.png",
        "tolerance.md",
        "stress_split.csv",
        "stress_episodes.csv",
    }
    assert written <= set(run["files"])
    with (out / "tolerance.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["value"] for r in rows] == [str(v) for v in tolerance.TOLERANCE_GRIDS["I_p_scale"].values]
    assert {r["parameter"] for r in rows} == {"I_p_scale"} and {r["n"] for r in rows} == {"2"}
    body = json.loads((out / "tolerance.json").read_text())
    assert body["steady_states"] == [] and len(body["stress_split"]) == sum(
        len(f.edges) - 1 for f in tolerance.STRESS_FACTORS.values()
    )
    assert "## I_p_scale" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--parameters", "pressure"], r"parameter = 'pressure' is not one of"),
        (["--parameters", "density_scale,density_scale"], r"parameters = .* each may be named once"),
        (
            ["--thrust-laws", "pulsed"],
            r"thrust_law = 'pulsed' is not one of \('held', 'bulge_tracking', 'station_keeping'\)",
        ),
        (["--episodes", "0"], r"--episodes 0 must be at least 1"),
        (["--stress-episodes", "-1"], r"--stress-episodes -1 must be at least 0"),
        (["--agents", "lqr,dqn"], r"agent = 'dqn' is not one of"),
        (["--episode-duration-s", "0"], r"episode_duration_s = 0.0 is outside the allowed range"),
    ],
)
def test_mistakes_are_one_line(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        cli.main(["tolerance", *argv, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("atmotether: error: ") and "Traceback" not in err, err
    assert re.search(message, err), err
    assert not (tmp_path / "x").exists()
