"""The one-command reproduction: report keys, the equilibria table and the figures."""

import json
import math

import pytest

from agents.errors import UserError
from scripts import reproduce_paper

# One test process runs the whole module (pytest-xdist): the reproduction's output, built once (about 2 minutes).
pytestmark = pytest.mark.xdist_group("reproduce")

ROW_KEYS = {
    "tether_length_km",
    "lambda",
    "converged",
    "altitude_km",
    "thrust_radial_N",
    "thrust_along_N",
    "orbital_rate_rad_s",
    "theta_t_rad",
    "theta_p_rad",
    "eigenvalues",
    "controllable",
}
RUN_KEYS = {"duration_s", "max_altitude_error_km", "final_altitude_error_km", "residual_altitude_oscillation_km"}
ORBIT_PHASES = 4  # the test's whole-orbit sweep: 0, pi/2, pi, 3pi/2 (the command's default is 8)
ORBIT_KEYS = {
    "bulge_amplitude",
    "orbits",
    "orbital_period_s",
    "recovery_s",
    "apex_phases_rad",
    "offsets_km",
    "runs",
    "summary",
    "mechanism_case",
    "trim",
}
ORBIT_ROW_KEYS = {
    "apex_phase_rad",
    "offset_km",
    "termination",
    "termination_time_s",
    "max_error_after_recovery_km",
    "residual_oscillation_km",
    "holds_within_1km",
    "wall_time_s",
}


@pytest.fixture(scope="module")
def output(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    reproduce_paper.main(["--out", str(out), "--orbit-phases", str(ORBIT_PHASES)])
    return out


def test_report_json_schema(output):
    report = json.loads((output / "report.json").read_text())
    rows = report["equilibria"]
    assert len(rows) == 5 * 41
    assert {r["tether_length_km"] for r in rows} == {180.0, 210.0, 240.0, 270.0, 300.0}
    for row in rows:
        assert row["converged"], (row["tether_length_km"], row["lambda"])
        assert ROW_KEYS <= set(row)
        assert len(row["eigenvalues"]) == 7 and all(len(e) == 2 for e in row["eigenvalues"])
        assert set(row["controllable"]) == {"all", "lambda", "thrust_radial", "thrust_along"}
    assert set(report["calibration"]) >= {"r_cp_m", "I_p_kg_m2"}
    assert len(report["lqr"]["K"]) == 7 and len(report["lqr"]["closed_loop_eigenvalues"]) == 7
    for key in ("fig10", "fig11"):
        assert RUN_KEYS <= set(report[key])
        assert report[key]["duration_s"] >= 3 * 2 * 3.14159 / 9.6e-4
    assert report["fig11"]["residual_altitude_oscillation_km"] < 1.0


def test_report_markdown_and_files(output):
    md = (output / "report.md").read_text()
    assert "| quantity | paper | ours | rel. diff |" in md
    for quantity in ("probe altitude", "thrust T_x", "plate eigenvalue", "LQR gain K[6]", "A_n[7,3]"):
        assert quantity in md
    report = json.loads((output / "report.json").read_text())
    for name in report["figures"]:
        assert (output / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in ("fig10_timeseries.csv", "fig11_timeseries.csv"):
        header = (output / name).read_text().splitlines()[0]
        assert header.startswith("t_s,altitude_error_km")


def test_report_orbit_section(output):
    report = json.loads((output / "report.json").read_text())
    orbit = report["orbit"]
    assert ORBIT_KEYS <= set(orbit)
    assert orbit["apex_phases_rad"] == pytest.approx([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
    assert set(orbit["runs"]) == set(orbit["summary"]) == {"held", "bulge_tracking"}
    for law, rows in orbit["runs"].items():
        assert len(rows) == 2 * ORBIT_PHASES, law
        for row in rows:
            assert ORBIT_ROW_KEYS <= set(row)
            assert row["termination"] in {"", "slack_tether", "flipped_probe", "altitude_error", "non_finite"}
            assert (row["residual_oscillation_km"] is None) == bool(row["termination"])
    held, tracking = orbit["summary"]["held"], orbit["summary"]["bulge_tracking"]
    assert held["hold"] < held["runs"] and 0.5 * math.pi in held["failing_phases_rad"]  # the paper's case
    assert tracking["hold"] == tracking["runs"]
    assert orbit["mechanism_case"]["held"]["termination"] == "slack_tether"
    trim = orbit["trim"]
    assert len(trim["held"]) == len(trim["bulge_tracking"]) == len(trim["density_factors"])
    assert 1.07 < trim["held_fold"]["density_factor"] < 1.08 and trim["bulge_tracking_fold"] is None
    assert all(m["min_residual"] > 1e-6 for m in trim["held_min_residual_beyond_fold"])
    md = (output / "report.md").read_text()
    assert "## Through the whole orbit" in md and "### Quasi-static trim" in md
    assert {"fig12_orbit_phases.png", "fig13_orbit_mechanism.png"} <= set(report["figures"])


def test_rejects_too_short_runs(tmp_path):
    with pytest.raises(UserError, match=r"--orbits = 1\.0 must be at least 3"):
        reproduce_paper.main(["--out", str(tmp_path), "--orbits", "1"])


def test_rejects_a_bad_number_of_orbit_phases(tmp_path):
    with pytest.raises(UserError, match=r"--orbit-phases = 0 is outside the allowed range \[1, 64\]"):
        reproduce_paper.main(["--out", str(tmp_path), "--orbit-phases", "0"])


def test_report_flexible_section(output):
    flexible = json.loads((output / "report.json").read_text())["flexible"]
    rod, kevlar = flexible["rod"], flexible["tethers"]["Kevlar 49, EA = 24 kN"]
    assert rod["plate_mode"][1] == pytest.approx(2.22, abs=0.01)
    assert kevlar["plate_mode"][1] == pytest.approx(5.4, abs=0.1) and kevlar["plate_mode"][0] < 0  # not the rod's
    assert kevlar["departure_angle_rad"] < 0.3 < rod["theta_t_rad"]
    assert 3.0 < kevlar["bow_km"] < 4.5
    assert kevlar["string_modes_rad_s"][0] == pytest.approx(0.0124, abs=3e-4)
    assert set(flexible["lengths"]) == {"250", "275", "300", "325"}
    md = (output / "report.md").read_text()
    assert "## The flexible tether" in md and "flexible_shapes.png" in md
