"""The one-command reproduction: report keys, the equilibria table and the figures."""

import json

import pytest

from scripts import reproduce_paper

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


@pytest.fixture(scope="module")
def output(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    reproduce_paper.main(["--out", str(out)])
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


def test_rejects_too_short_runs(tmp_path):
    with pytest.raises(SystemExit):
        reproduce_paper.main(["--out", str(tmp_path), "--orbits", "1"])
