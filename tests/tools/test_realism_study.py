"""The study's real-robot conditions: draws, the per-condition report, crossings between samples."""

import numpy as np
import pytest

from safefilter.cruise.params import CruiseParams
from safefilter.tools.study import CONDITIONS, StudyConfig, draw_scenario, run_plant, summarise


def test_each_condition_changes_only_its_own_field_on_the_same_plant():
    config = StudyConfig(plants=3, seed=5)
    for i in range(3):
        ideal = draw_scenario(config, i)
        for condition in CONDITIONS[1:]:
            sc = draw_scenario(config, i, condition)
            assert (sc.tau_hat, sc.k_hat, sc.front.p0, sc.front.v0) == (ideal.tau_hat, ideal.k_hat, ideal.front.p0,
                                                                        ideal.front.v0)
            changed = {name for name in ("cmd_delay", "tau2", "odom_latency") if getattr(sc, name) > 0.0}
            expected = {"command_delay": {"cmd_delay"}, "second_pole": {"tau2"}, "odometry_latency": {"odom_latency"}}
            assert changed == expected.get(condition, set())
            assert (sc.front.profile == "braking") == condition.startswith("front_braking")
        assert 0.02 <= draw_scenario(config, i, "command_delay").cmd_delay <= 0.1
        assert 0.3 <= draw_scenario(config, i, "front_braking").front.decel <= 1.5


@pytest.mark.parametrize("changes, field", [(dict(conditions=("fog",)), "conditions"), (dict(tau2=(0.0, 0.05)), "tau2"),
                                            (dict(cmd_delay=(-0.1, 0.1)), "cmd_delay"),
                                            (dict(front_decel=(1.0, 0.5)), "front_decel")])
def test_bad_condition_settings_name_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        StudyConfig(**changes)


def test_summary_counts_crossings_between_samples_falsified_stuck_and_fallback_share():
    base = dict(law="adaptive/predictive", J_ratio=1.0, n_relaxed=0, horizon_fallbacks=0, braking_fallbacks=0, ticks=100)
    rows = [dict(base, condition="command_delay", max_c=-0.01, max_c_between=0.002, falsified=True, stuck=True,
                 fallback_ticks=80),
            dict(base, condition="command_delay", max_c=-0.02, max_c_between=-0.01, falsified=False, stuck=False,
                 fallback_ticks=0, J_ratio=3.0)]
    s = summarise(rows)["command_delay adaptive/predictive"]
    assert (s["runs_violating"], s["runs_violating_between"]) == (0, 1)
    assert (s["falsified"], s["stuck"], s["fallback_share"]) == (1, 1, 0.4)
    assert s["max_c_between"] == 0.002 and s["median"] == 2.0


def test_a_pushy_controller_behind_a_hard_braking_front_crosses_with_hocbf():
    """The instrument sees what the issue measured: hocbf lets u_max through behind a front that
    brakes at 1.5 m/s^2, and c > 0 is counted (samples and between)."""
    config = StudyConfig(plants=2, seed=0, modes=("hocbf",), nominals=("receding",), front_decel=(1.5, 1.5),
                         front_gap=(2.5, 2.5), front_speed=(0.3, 0.3), conditions=("front_braking_pushy",),
                         params=CruiseParams(sampling="exact", alpha1=30.0))
    (row,) = run_plant(config, 1)
    assert row["max_c_between"] > 0.01 and row["max_c_between"] >= row["max_c"]
    assert np.isfinite(row["J_ratio"]) and not row["stuck"]


def test_the_study_command_prints_the_per_condition_table(tmp_path, capsys):
    from safefilter.cli import main

    rc = main(["study", "--out", str(tmp_path), "--plants", "2", "--modes", "hocbf", "--nominals", "receding",
               "--T", "3", "--conditions", "ideal", "odometry_latency", "--odom-latency", "0.05", "0.05"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| odometry_latency hocbf/receding | " in out and "| hocbf/receding | " in out
    import csv

    rows = list(csv.DictReader(open(tmp_path / "study.csv")))
    assert [r["condition"] for r in rows] == ["ideal", "odometry_latency"] * 2
    assert {float(r["odom_latency"]) for r in rows if r["condition"] == "odometry_latency"} == {0.05}
    assert main(["study", "--out", str(tmp_path), "--plants", "1", "--tau2", "0", "0.05", "--realism"]) == 2


def test_the_braking_floor_is_below_every_run_of_a_filter_safe_behind_braking_fronts():
    """A filter told ``front_decel_max`` keeps, from every tick, a stop behind a front that would
    brake then, so its run is feasible for the floor's QP: ``J_act >= J_floor >= J*``. Without the
    bound there is no floor (NaN)."""
    from safefilter import preset

    params, mode = preset("real", v_noise_bound=0.002, p_noise_bound=0.002)
    config = StudyConfig(plants=2, seed=0, params=params, modes=(mode,), nominals=(params.nominal,), v_noise=0.002,
                         p_noise=0.002, conditions=("ideal", "command_delay", "second_pole"))
    rows = run_plant(config, 0) + run_plant(config, 1)
    for row in rows:
        assert row["J_star"] <= row["J_floor"] * (1 + 1e-6)
        assert row["J_floor_ratio"] >= 1.0 - 1e-6 and row["J_floor_ratio"] <= row["J_ratio"]
    assert max(r["J_floor"] / r["J_star"] for r in rows) > 1.01  # the floor asks for something
    untold = run_plant(StudyConfig(plants=1, seed=0, modes=("robust",), nominals=("receding",)), 0)
    assert all(np.isnan(r["J_floor"]) and np.isnan(r["J_floor_ratio"]) for r in untold)
