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


def _replay_paper_law(t, controller):
    """The paper's switching law on the plant, computed without safefilter's simulation: the
    unconstrained PMP arc (planned at t = 0 on the controller's model) clamped to U until the first
    sample with c >= 0, then the constrained arc v_f/k clamped to U; the plant integrated by scipy.
    Returns the commands (one per hold) and c at every sample."""
    from scipy.integrate import solve_ivp

    from safefilter.cruise.pmp import u_unconstrained

    sc, p = PAPER, PAPER.params
    model = p.replace(tau=controller[0], k=controller[1])
    x = np.array([sc.p0, sc.v0])
    latched, us, cs = False, [], []
    for i, ti in enumerate(t):
        p_f = sc.front.p0 + sc.front.v0 * ti
        c = p.delta - p.xi * (p_f - x[0])
        cs.append(c)
        if i == len(t) - 1:
            break
        latched = latched or c >= 0.0
        arc = sc.front.v0 / model.k if latched else float(u_unconstrained(ti, sc.v0, model))
        u = min(max(arc, p.u_min), p.u_max)
        us.append(u)
        sol = solve_ivp(lambda _t, y: [y[1], (sc.k_hat * u - y[1]) / sc.tau_hat], (0.0, p.dt), x,
                        rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
    return np.array(us), np.array(cs)


def test_paper_writes_csv_figures_and_reports_the_violation(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    col = _check_outputs(tmp_path)
    delta, xi = PAPER.params.delta, PAPER.params.xi
    # the CSV is self-consistent: c = delta - xi*(p_front - p)
    np.testing.assert_allclose(col["c_opt"], delta - xi * (col["p_front"] - col["p_opt"]), atol=1e-12)
    np.testing.assert_allclose(col["c_mb"], delta - xi * (col["p_front"] - col["p_mb"]), atol=1e-12)
    # the paper law violates its own constraint at the end, in both runs, by the amount an
    # independent replay of the paper's law on the plant gives (_replay_paper_law)
    for run, controller in (("opt", (0.1, 1.4)), ("mb", (0.3, 1.2))):
        c = col[f"c_{run}"]
        u_expect, c_expect = _replay_paper_law(col["t"], controller)
        np.testing.assert_allclose(col[f"u_{run}"][:-1], u_expect, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c, c_expect, atol=1e-8)
        assert c[-1] > 0.3 and c[-1] == pytest.approx(np.max(c), abs=0.02), (run, c[-1])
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
    ("node", "safefilter.ros.node", "main"),
    ("limo-sim", "safefilter.ros.limo_sim", "main"),
    ("plot", "safefilter.tools.plot", "plot_main"),
    ("identify", "safefilter.tools.identify", "main"),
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
