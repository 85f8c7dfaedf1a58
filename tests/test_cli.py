"""The command line: ``safefilter paper`` / ``compare`` outputs, and delegation to the ROS tools."""

import csv
import os
import re
import subprocess
import sys
import types

import numpy as np
import pytest

from safefilter import PAPER
from safefilter.cli import main

COLUMNS = ["t", "u_opt", "u_mb", "p_opt", "p_mb", "p_front", "c_opt", "c_mb"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def _check_outputs(out):
    header, data = _read_csv(os.path.join(out, "paper.csv"))
    assert header == COLUMNS
    n = round(PAPER.params.T / PAPER.params.dt)
    assert data.shape == (n + 1, len(COLUMNS))
    for name in ("control_inputs.png", "positions.png"):
        with open(os.path.join(out, name), "rb") as fh:
            blob = fh.read()
        assert blob.startswith(PNG_MAGIC) and len(blob) > 10_000, name
    return dict(zip(COLUMNS, data.T))


def test_paper_writes_csv_figures_and_reports_the_violation(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    col = _check_outputs(tmp_path)
    delta, xi = PAPER.params.delta, PAPER.params.xi
    # the CSV is self-consistent: c = delta - xi*(p_front - p)
    np.testing.assert_allclose(col["c_opt"], delta - xi * (col["p_front"] - col["p_opt"]), atol=1e-12)
    np.testing.assert_allclose(col["c_mb"], delta - xi * (col["p_front"] - col["p_mb"]), atol=1e-12)
    # the paper law violates its own constraint by about 0.4 m at the end, in both runs
    for run in ("opt", "mb"):
        c = col[f"c_{run}"]
        assert 0.3 < c[-1] < 0.5 and c[-1] == pytest.approx(np.max(c), abs=0.02), (run, c[-1])
        line = next(s for s in out.splitlines() if s.strip().startswith(run + " "))
        printed_c = float(re.search(r"largest c = ([-+0-9.]+) m", line).group(1))
        printed_gap = float(re.search(r"final gap p_f - p = ([-+0-9.]+) m", line).group(1))
        assert printed_c == pytest.approx(np.max(c), abs=1e-4)
        assert printed_gap == pytest.approx(col["p_front"][-1] - col[f"p_{run}"][-1], abs=1e-4)
        t_sw = float(re.search(r"switch at ([0-9.]+) s", line).group(1))
        assert 6.5 <= t_sw <= 6.7
    share = float(re.search(r"u_opt == u_mb on ([0-9.]+)%", out).group(1))
    ticks = ~np.isnan(col["u_opt"])
    assert share == pytest.approx(100.0 * np.mean(col["u_opt"][ticks] == col["u_mb"][ticks]), abs=0.05)
    assert "violates its own constraint" in out
    # and ours, on the same numbers, keeps the gap (the line is checked against its own run)
    line = next(s for s in out.splitlines() if "safefilter robust" in s)
    ours_c = float(re.search(r"largest c = ([-+0-9.]+) m", line).group(1))
    assert ours_c < 0.0
    from safefilter import simulate
    from safefilter.cli import COMPARE_PARAMS, CONTROLLER_MB

    ours = simulate(PAPER, mode="robust", controller=CONTROLLER_MB, params=PAPER.params.replace(**COMPARE_PARAMS))
    assert ours_c == pytest.approx(ours.max_c, abs=1e-4)


def test_python_dash_m_safefilter_paper(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "safefilter", "paper", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "final gap" in proc.stdout
    _check_outputs(tmp_path / "o")


def test_compare_table(tmp_path, capsys):
    assert main(["compare", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    with open(tmp_path / "compare.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert (tmp_path / "compare.md").read_text().count("\n") == len(rows) + 2
    assert {r["law"] for r in rows} == {"paper-opt", "paper-mb", "hocbf", "robust"}
    assert {r["scenario"] for r in rows} == {"paper", "u_min=0", "braking", "stop_and_go"}
    for r in rows:
        assert r["scenario"] in out and r["law"] in out
        if float(r["max_c"]) <= 0.0:  # a safe run cannot beat the optimum
            assert float(r["J_ratio"]) >= 1.0 - 1e-9, r
        if r["law"] == "robust" and r["scenario"] != "paper":
            assert float(r["max_c"]) <= 1e-9, r
    paper_law = [r for r in rows if r["scenario"] == "paper" and r["law"].startswith("paper")]
    assert all(float(r["max_c"]) > 0.3 and int(r["n_relaxed"]) > 0 for r in paper_law)


@pytest.mark.parametrize("command, module, func", [
    ("node", "safefilter.ros_node", "main"),
    ("limo-sim", "safefilter.limo_sim", "main"),
    ("plot", "safefilter.bag", "plot_main"),
])
def test_ros_subcommands_delegate_with_their_own_flags(command, module, func, monkeypatch):
    seen = []
    fake = types.ModuleType(module)
    setattr(fake, func, lambda argv: seen.append(argv) or 7)
    monkeypatch.setitem(sys.modules, module, fake)
    assert main([command, "--ros-args", "-p", "mode:=robust", "--help"]) == 7
    assert seen == [["--ros-args", "-p", "mode:=robust", "--help"]]


def test_missing_out_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["paper"])
    assert exc.value.code == 2
    assert "--out" in capsys.readouterr().err
