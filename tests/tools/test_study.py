"""The random-plant study (``safefilter study``): its family, its rows against J*, its outputs."""

import csv
import math
import os
import re

import numpy as np
import pytest

from safefilter.cli import main
from safefilter.names import MODES
from safefilter.names import NOMINAL_VARIANTS
from safefilter.tools.simulation import simulate
from safefilter.tools.study import CSV_COLUMNS, StudyConfig, draw_scenario, run_study, summarise

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def small():
    config = StudyConfig(plants=4, seed=3)
    return config, run_study(config)


def test_family_is_drawn_inside_its_ranges_and_reproducible():
    config = StudyConfig(plants=50, seed=11)
    scs = [draw_scenario(config, i) for i in range(config.plants)]
    tau = np.array([s.tau_hat for s in scs])
    k = np.array([s.k_hat for s in scs])
    vf = np.array([s.front.v0 for s in scs])
    gap = np.array([s.front.p0 - s.p0 for s in scs])
    assert 0.05 <= tau.min() and tau.max() <= 0.5 and tau.max() - tau.min() > 0.3
    assert 0.8 <= k.min() and k.max() <= 2.0 and k.max() - k.min() > 0.8
    assert 0.05 <= vf.min() and vf.max() <= 0.3
    assert 2.5 <= gap.min() and gap.max() <= 6.0
    assert all(s.front.profile == "constant" and s.v0 == 0.5 for s in scs)
    # a plant is named by (seed, i) alone
    assert draw_scenario(StudyConfig(plants=1, seed=11), 7) == scs[7]
    assert draw_scenario(StudyConfig(plants=1, seed=12), 7).tau_hat != scs[7].tau_hat
    p = config.controller_params()
    assert (p.u_min, p.u_max, p.tau, p.k) == (0.0, 0.4, 0.3, 1.2)
    assert (p.tau_lo, p.tau_hi, p.k_lo, p.k_hi) == (0.05, 0.5, 0.8, 2.0)


def test_every_mode_and_nominal_is_a_law(small):
    config, rows = small
    assert config.modes == tuple(MODES) and config.nominals == tuple(NOMINAL_VARIANTS)
    laws = {(r["mode"], r["nominal"]) for r in rows}
    assert laws == {(m, n) for m in MODES for n in NOMINAL_VARIANTS}
    assert len(rows) == config.plants * len(laws)


def test_rows_are_the_runs_they_name(small):
    config, rows = small
    for r in rows[:: len(MODES)]:
        sc = draw_scenario(config, r["plant"])
        tr = simulate(sc, mode=r["mode"], params=config.controller_params(r["nominal"], (sc.tau_hat, sc.k_hat), r["mode"]))
        assert tr.J_act == r["J_act"] and tr.max_c == r["max_c"]
        assert r["J_ratio"] == pytest.approx(r["J_act"] / r["J_star"], rel=1e-15)


def test_no_safe_run_beats_the_optimum(small):
    # J* is the least cost of any input sequence that keeps c <= 0: a run that
    # kept the gap cannot cost less (up to the optimum's solver tolerance)
    _, rows = small
    safe = [r for r in rows if r["max_c"] <= 0.0 and r["optimum_feasible"]]
    assert len(safe) >= 8
    for r in safe:
        assert r["J_ratio"] >= 1.0 - 1e-6, r
    # robust is safe for every plant of its box, which holds the family
    assert all(r["max_c"] <= 0.0 for r in rows if r["mode"] == "robust")


def test_summary_medians_and_percentiles(small):
    _, rows = small
    s = summarise(rows)
    for law, stats in s.items():
        ratio = sorted(r["J_ratio"] for r in rows if r["law"] == law)
        assert stats["runs"] == len(ratio) == 4
        assert stats["median"] == pytest.approx((ratio[1] + ratio[2]) / 2)
        assert ratio[2] <= stats["p90"] <= ratio[3]
        assert stats["max_c"] == max(r["max_c"] for r in rows if r["law"] == law)


def test_bad_configuration_names_the_field():
    for kw, name in ((dict(plants=0), "plants"), (dict(tau_range=(0.5, 0.05)), "tau_range"),
                     (dict(modes=("nope",)), "modes"), (dict(nominals=("nope",)), "nominals"),
                     (dict(model=(0.0, 1.0)), "model"), (dict(v_noise=-1.0), "v_noise"),
                     (dict(k_range=(0.0, 1.0)), "k_range")):
        with pytest.raises(ValueError, match=name):
            StudyConfig(**kw)


def _same_row(a, b):
    """Equal rows, a NaN (no braking floor: the filter is not told ``front_decel_max``) equal to a NaN."""
    def same(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
    return a.keys() == b.keys() and all(same(a[key], b[key]) for key in a)


def test_processes_give_the_same_rows(small):
    config, rows = small
    parallel = run_study(StudyConfig(plants=2, seed=3), jobs=2)
    assert len(parallel) == 2 * len(rows) // 4
    assert all(_same_row(a, b) for a, b in zip(parallel, rows))


def test_cli_writes_csv_and_figure_and_prints_the_summary(tmp_path, capsys):
    assert main(["study", "--plants", "3", "--seed", "5", "--out", str(tmp_path), "--modes", "hocbf", "robust",
                 "--nominals", "open_loop"]) == 0
    out = capsys.readouterr().out
    with open(tmp_path / "study.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert tuple(table[0]) == CSV_COLUMNS
    assert len(table) == 6 and {r["law"] for r in table} == {"hocbf/open_loop", "robust/open_loop"}
    with open(tmp_path / "study.png", "rb") as fh:
        assert fh.read(8) == PNG_MAGIC
    for law in ("hocbf/open_loop", "robust/open_loop"):
        ratio = np.array([float(r["J_ratio"]) for r in table if r["law"] == law])
        line = next(s for s in out.splitlines() if s.startswith(law))
        median, p90 = (float(x) for x in re.split(r"\s+", line)[1:3])
        assert median == pytest.approx(np.median(ratio), abs=5e-4)
        assert p90 == pytest.approx(np.percentile(ratio, 90), abs=5e-4)
    assert os.path.exists(tmp_path / "study.csv")


def test_cli_refuses_a_bad_range(tmp_path, capsys):
    assert main(["study", "--plants", "2", "--out", str(tmp_path), "--tau-range", "0.5", "0.1"]) == 2
    assert "tau_range" in capsys.readouterr().err


def test_noise_is_seeded_per_plant_and_given_to_the_filter():
    quiet = StudyConfig(plants=2, seed=8, modes=("adaptive",), nominals=("predictive",),
                        params=StudyConfig().params.replace(sampling="exact"))
    noisy = StudyConfig(plants=2, seed=8, modes=("adaptive",), nominals=("predictive",), v_noise=0.002,
                        p_noise=0.002, params=quiet.params)
    a, b, c = run_study(quiet), run_study(noisy), run_study(noisy)
    assert b == c  # the noise of plant i comes from (seed, i): the same rows every time
    assert [r["tau_hat"] for r in a] == [r["tau_hat"] for r in b]  # same plants with and without noise
    assert all(r["noise_seed"] == -1 for r in a) and len({r["noise_seed"] for r in b}) == 2
    assert all(x["J_act"] != y["J_act"] for x, y in zip(a, b))
    p = noisy.controller_params()
    assert (p.v_noise_bound, p.p_noise_bound, p.sampling) == (0.002, 0.002, "exact")
    # the adaptive mode with the bounds given holds the gap on these plants despite the noise
    assert all(r["max_c"] <= 0.0 for r in b)


def test_box_is_plant_tells_the_filter_the_true_plant():
    """``box_is_plant``: the robust/adaptive box is the run's own plant (a point); the CLI's flag reaches
    the runs (the CSV's cost is that of the run on the point box, not on the family's)."""
    config = StudyConfig(plants=1, seed=2, model=None, box_is_plant=True, modes=("robust",), nominals=("open_loop",))
    params = config.controller_params("open_loop", (0.21, 1.37), "robust")
    assert (params.tau, params.k, params.tau_lo, params.tau_hi, params.k_lo, params.k_hi) == (0.21, 1.37, 0.21, 0.21,
                                                                                              1.37, 1.37)
    family = StudyConfig(plants=1, seed=2, model=None).controller_params("open_loop", (0.21, 1.37), "robust")
    assert (family.tau_lo, family.tau_hi, family.k_lo, family.k_hi) == (0.05, 0.5, 0.8, 2.0)
    with pytest.raises(ValueError, match="box_is_plant"):
        StudyConfig(box_is_plant="yes")


def test_cli_box_is_plant_runs_on_the_point_box(tmp_path):
    assert main(["study", "--plants", "1", "--seed", "2", "--out", str(tmp_path), "--modes", "robust",
                 "--nominals", "open_loop", "--model-is-plant", "--box-is-plant"]) == 0
    with open(tmp_path / "study.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    costs = {}
    for box_is_plant in (True, False):
        config = StudyConfig(plants=1, seed=2, model=None, box_is_plant=box_is_plant)
        sc = draw_scenario(config, 0)
        costs[box_is_plant] = simulate(sc, mode="robust", params=config.controller_params(
            "open_loop", (sc.tau_hat, sc.k_hat), "robust")).J_act
    assert float(row["J_act"]) == costs[True] != costs[False]


def test_odom_jitter_reaches_every_condition():
    config = StudyConfig(plants=1, seed=4, odom_jitter=0.001, conditions=("ideal", "command_delay"))
    for condition in ("ideal", "command_delay", "front_braking"):
        assert draw_scenario(config, 0, condition).odom_jitter == 0.001
    assert draw_scenario(StudyConfig(plants=1, seed=4), 0).odom_jitter == 0.0
    with pytest.raises(ValueError, match="odom_jitter"):
        StudyConfig(odom_jitter=-0.001)


def test_cli_odom_jitter_makes_the_ages_differ(tmp_path):
    """``--odom-jitter`` reaches the runs: the same study with and without it costs differently."""
    costs = []
    for extra in ([], ["--odom-jitter", "0.01"]):
        out = tmp_path / str(len(costs))
        assert main(["study", "--plants", "1", "--seed", "4", "--out", str(out), "--modes", "robust", "--nominals",
                     "open_loop", *extra]) == 0
        with open(out / "study.csv", newline="") as fh:
            (row,) = list(csv.DictReader(fh))
        costs.append(float(row["J_act"]))
    assert costs[0] != costs[1]
