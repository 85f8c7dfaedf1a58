"""``safefilter identify``: simulated runs of known plants (exact zero-order hold, bounded noise) in every input form.

The runs are made by the plant's closed form (:func:`safefilter.cruise.plant.zoh_step`,
the same as ``limo-sim``'s) with a seeded random staircase of commands; the
truth is known, so the tests check what identification promises: without noise
the estimates are the plant (within 2%, in fact to ~1e-12); with noise the 95%
intervals cover the truth at their nominal rate and the set-membership box
always does.
"""

import math
import re

import numpy as np
import pytest
import yaml
from tests.bagfiles import odometry, plant_run, twist, twist_stamped, write_bag

from safefilter.tools.identify import (
    MIN_SAMPLES,
    IdentificationError,
    Run,
    identify,
    load_npz,
    main,
    resample,
)

DT = 0.1
PLANTS = [(0.1, 1.4), (0.05, 0.8), (0.5, 2.0), (0.3, 1.2)]


def _run(t, v_meas, u):
    return Run(t, v_meas, np.append(u, np.nan), np.ones(len(u), bool), DT, "simulated")


def _write_npz(path, t, v, v_meas, u):
    """A file in the layout of limo-sim's log_path: one row per scenario tick, no command at the last."""
    n = len(u)
    np.savez(path, t=t, p=np.zeros(n + 1), v=v, p_f=np.zeros(n + 1), v_f=np.zeros(n + 1),
             u=np.append(u, np.nan), missed=np.zeros(n + 1, bool), p_meas=np.zeros(n + 1), v_meas=v_meas,
             nonfinite=np.zeros(n + 1, bool))
    return path


@pytest.mark.parametrize("tau, k", PLANTS)
def test_noiseless_runs_give_the_plant(tau, k):
    t, v, v_meas, u = plant_run(tau, k, DT, 150, v0=0.5, seed=3)
    ident = identify(_run(t, v_meas, u), noise_bound=0.0)
    assert ident.tau == pytest.approx(tau, rel=1e-9)  # the target is 2%; exact data give rounding only
    assert ident.k == pytest.approx(k, rel=1e-9)
    assert ident.tau_ci[0] <= ident.tau <= ident.tau_ci[1]
    # the set-membership box for W = 0 is the plant itself, rounded outwards only
    tau_lo, tau_hi, k_lo, k_hi = ident.box
    assert tau_lo <= tau <= tau_hi and k_lo <= k <= k_hi
    assert tau_hi - tau_lo < 1e-9 and k_hi - k_lo < 1e-9


def test_noisy_runs_intervals_cover_the_truth_at_their_nominal_rate():
    """200 plants drawn from the adaptive mode's prior box, 150 ticks each, speed noise 2 mm/s."""
    rng = np.random.default_rng(7)
    noise, n_runs = 0.002, 200
    hits_tau = hits_k = 0
    widths = []
    for seed in range(n_runs):
        tau, k = rng.uniform(0.05, 0.5), rng.uniform(0.8, 2.0)
        t, _, v_meas, u = plant_run(tau, k, DT, 150, v0=0.5, seed=seed, noise=noise)
        ident = identify(_run(t, v_meas, u), noise_bound=noise)
        hits_tau += ident.tau_ci[0] <= tau <= ident.tau_ci[1]
        hits_k += ident.k_ci[0] <= k <= ident.k_ci[1]
        tau_lo, tau_hi, k_lo, k_hi = ident.box
        assert tau_lo <= tau <= tau_hi and k_lo <= k <= k_hi, (seed, tau, k, ident.box)  # guaranteed, every run
        assert abs(ident.tau / tau - 1.0) < 0.02 and abs(ident.k / k - 1.0) < 0.02  # measured <= 0.9%, 0.19%
        widths.append(((tau_hi - tau_lo) / tau, (k_hi - k_lo) / k))
    # nominal 95%: binomial spread over 200 runs is ~1.5%, so 90-99% (measured: 94% and 96%)
    assert 0.90 <= hits_tau / n_runs <= 0.99
    assert 0.90 <= hits_k / n_runs <= 0.99
    # the box is informative: median relative width 3.3% in tau, 0.74% in k (measured)
    w_tau, w_k = np.median(widths, axis=0)
    assert w_tau < 0.06 and w_k < 0.015


def test_a_noise_bound_below_the_actual_noise_falsifies_the_model():
    t, _, v_meas, u = plant_run(0.1, 1.4, DT, 150, v0=0.5, seed=1, noise=0.01)
    ident = identify(_run(t, v_meas, u), noise_bound=0.01)
    assert ident.box[0] <= 0.1 <= ident.box[1]
    with pytest.raises(IdentificationError, match="falsify the model for noise bound 0.0001") as exc:
        identify(_run(t, v_meas, u), noise_bound=1e-4)
    # the bound it suggests is one for which the set is not empty
    w = float(re.search(r"with W >= (\S+) m/s the least-squares fit explains every tick", str(exc.value)).group(1))
    assert w < 0.01
    identify(_run(t, v_meas, u), noise_bound=w * 1.001)  # the printed value is rounded to 3 digits


def test_too_few_samples_and_no_excitation_are_errors_naming_the_problem():
    t, _, v_meas, u = plant_run(0.1, 1.4, DT, MIN_SAMPLES - 1, v0=0.0, seed=1)
    with pytest.raises(IdentificationError, match=f"too few samples: {MIN_SAMPLES - 1} valid"):
        identify(_run(t, v_meas, u))
    # a steady state: constant command, speed at k*u from the start
    u = np.full(100, 0.3)
    t, _, v_meas, _ = plant_run(0.1, 1.4, DT, 100, v0=1.4 * 0.3, commands=u)
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(_run(t, v_meas, u))
    # standing still
    t, _, v_meas, _ = plant_run(0.1, 1.4, DT, 100, v0=0.0, commands=np.zeros(100))
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(_run(t, v_meas, np.zeros(100)))
    # a steady state seen through noise: both columns nearly constant, nothing determined
    u = np.full(100, 0.3)
    t, _, v_meas, _ = plant_run(0.1, 1.4, DT, 100, v0=1.4 * 0.3, commands=u, noise=0.002, seed=2)
    with pytest.raises(IdentificationError, match="excitation"):
        identify(_run(t, v_meas, u))


def test_a_constant_command_from_rest_is_enough():
    """One step response determines both: the decay gives a, the level gives b."""
    u = np.full(60, 0.3)
    t, _, v_meas, _ = plant_run(0.3, 1.2, DT, 60, v0=0.0, commands=u)
    ident = identify(_run(t, v_meas, u))
    assert ident.tau == pytest.approx(0.3, rel=1e-9) and ident.k == pytest.approx(1.2, rel=1e-9)


def test_resample_to_the_command_ticks_interpolates_skips_gaps_and_missed_ticks():
    t, v, _, u = plant_run(0.3, 1.2, DT, 100, v0=0.5, seed=4)
    # odometry at 50 Hz on the ticks' grid (every fifth sample is a tick), with a 0.5 s dropout
    fine_t = np.arange(0, 100 * 5 + 1) * DT / 5
    fine_v = np.interp(fine_t, t, v)
    fine_v[::5] = v  # exact on the ticks
    drop = (fine_t > 3.02) & (fine_t < 3.58)
    cmd_t = t[:-1].copy()
    keep = np.ones(100, bool)
    keep[70] = False  # a missed command: ticks 69 -> 71 are two ticks apart
    run = resample(fine_t[~drop], fine_v[~drop], cmd_t[keep], u[keep])
    assert run.dt == pytest.approx(DT)
    assert "without odometry" in " ".join(run.notes) and "not one tick" in " ".join(run.notes)
    x, uu, y, tk = run.triples()
    # every triple is exact: the speeds on the ticks, the command held over the tick
    i = np.round(tk / DT).astype(int)
    np.testing.assert_allclose(x, v[i], rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, v[i + 1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(uu, u[i])
    assert not np.any((tk > 3.0 - 1e-9) & (tk < 3.6))  # around the dropout
    assert 69 not in i and 70 not in i
    ident = identify(run)
    assert ident.tau == pytest.approx(0.3, rel=1e-9) and ident.k == pytest.approx(1.2, rel=1e-9)


# --------------------------------------------------------------------------- files and the CLI
def test_cli_on_a_limo_sim_log_prints_and_writes_loadable_parameters(tmp_path, capsys):
    tau, k, noise = 0.2, 1.1, 0.002
    t, v, v_meas, u = plant_run(tau, k, DT, 200, v0=0.5, seed=11, noise=noise)
    log = _write_npz(tmp_path / "sim_log.npz", t, v, v_meas, u)
    out = tmp_path / "out"
    assert main([str(log), "--noise-bound", str(noise), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    ident = identify(load_npz(log), noise_bound=noise)
    assert f"tau = {ident.tau:.6g} s" in printed and f"k   = {ident.k:.6g}" in printed
    assert "set membership (noise bound 0.002 m/s" in printed and "speeds v_meas" in printed
    params = yaml.safe_load((out / "identified.yaml").read_text())
    assert list(params) == ["safety_filter"] and list(params["safety_filter"]) == ["ros__parameters"]
    p = params["safety_filter"]["ros__parameters"]
    assert set(p) == {"tau", "k", "tau_lo", "tau_hi", "k_lo", "k_hi"}
    assert (p["tau_lo"], p["tau_hi"], p["k_lo"], p["k_hi"]) == ident.box
    assert p["tau_lo"] <= tau <= p["tau_hi"] and p["k_lo"] <= k <= p["k_hi"]
    assert p["tau_lo"] <= p["tau"] <= p["tau_hi"] and p["k_lo"] <= p["k"] <= p["k_hi"]
    # the values are the node's: its configuration accepts them in robust mode
    from safefilter.ros.logic import NodeConfig

    cfg = NodeConfig.from_values({**p, "mode": "robust"})
    assert cfg.params.tau_lo == p["tau_lo"] and cfg.params.k_hi == p["k_hi"]
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "identification.png")
    assert img.shape[0] > 300 and float(np.std(img[..., :3])) > 0.01


def test_without_a_noise_bound_the_parameters_carry_the_95_percent_intervals(tmp_path):
    t, v, v_meas, u = plant_run(0.2, 1.1, DT, 200, v0=0.5, seed=12, noise=0.002)
    log = _write_npz(tmp_path / "sim_log.npz", t, v, v_meas, u)
    assert main([str(log), "--out", str(tmp_path)]) == 0
    text = (tmp_path / "identified.yaml").read_text()
    assert "95% intervals" in text
    p = yaml.safe_load(text)["safety_filter"]["ros__parameters"]
    ident = identify(load_npz(log))
    assert (p["tau_lo"], p["tau_hi"]) == ident.tau_ci and (p["k_lo"], p["k_hi"]) == ident.k_ci


def _bag_messages(tau, k, n, noise=0.0, ego="/limo_1/odometry/filtered", cmd="/limo_1/cmd_vel"):
    """A robot's recording: ego odometry at 50 Hz (on the ticks' grid), commands at 10 Hz, decoys."""
    from safefilter.cruise.plant import zoh_step

    t, v, v_meas, u = plant_run(tau, k, DT, n, v0=0.2, seed=5, noise=noise)
    t0 = 1_700_000_000 * 10**9  # wall-clock stamps, as ros2 bag record writes them
    tick_ns = int(DT * 1e9)
    msgs = []
    for j in range(n + 1):
        msgs.append((ego, "odom", t0 + j * tick_ns, odometry(t0 + j * tick_ns, 0.0, v_meas[j])))
        if j < n:
            msgs.append((cmd, "cmd", t0 + j * tick_ns, twist(u[j])))
            for m in range(1, 5):  # in-between odometry: the plant's speed within the hold
                ts = t0 + j * tick_ns + m * tick_ns // 5
                msgs.append((ego, "odom", ts, odometry(ts, 0.0, zoh_step(0.0, v[j], u[j], m * DT / 5, tau, k)[1])))
        msgs.append(("/limo_2/odometry/filtered", "odom", t0 + j * tick_ns, odometry(t0 + j * tick_ns, 4.0, 0.1)))
        msgs.append(("/limo_2/cmd_vel", "cmd", t0 + j * tick_ns, twist(0.1)))
    return msgs


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_cli_on_bags_of_both_storage_formats(tmp_path, storage, capsys):
    bag = write_bag(tmp_path / f"bag_{storage}", _bag_messages(0.1, 1.4, 120), storage=storage, version=8)
    assert (storage == "sqlite3") == any(p.suffix == ".db3" for p in bag.iterdir())
    out = tmp_path / "out"
    assert main([str(bag), "--noise-bound", "0.0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "ego odometry /limo_1/odometry/filtered (the node's default name)" in printed
    assert "commands /limo_1/cmd_vel (the node's default name)" in printed
    assert "119 triples" in printed  # 120 commands, each triple ends at the next and "header stamps" in printed
    p = yaml.safe_load((out / "identified.yaml").read_text())["safety_filter"]["ros__parameters"]
    assert p["tau"] == pytest.approx(0.1, rel=1e-6) and p["k"] == pytest.approx(1.4, rel=1e-6)
    assert p["tau_lo"] <= 0.1 <= p["tau_hi"] and p["k_lo"] <= 1.4 <= p["k_hi"]


def test_stamped_commands_are_read_too(tmp_path, capsys):
    """The node publishes TwistStamped with enable_stamped_cmd_vel (nav2, twist_mux's use_stamped)."""
    msgs = [(topic, "cmd_stamped", t, twist_stamped(t, m.linear.x)) if kind == "cmd" else (topic, kind, t, m)
            for topic, kind, t, m in _bag_messages(0.3, 1.2, 60)]
    bag = write_bag(tmp_path / "bag", msgs)
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 0
    assert "commands /limo_1/cmd_vel (the node's default name)" in capsys.readouterr().out
    p = yaml.safe_load((tmp_path / "o" / "identified.yaml").read_text())["safety_filter"]["ros__parameters"]
    assert p["tau"] == pytest.approx(0.3, rel=1e-6) and p["k"] == pytest.approx(1.2, rel=1e-6)


def test_bag_topics_by_option_and_the_errors_naming_them(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", _bag_messages(0.3, 1.2, 60, ego="/robot/odom", cmd="/robot/cmd"))
    # two odometry and two twist topics, none with the default names for the ego: ambiguous
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no ego topic found" in err and "/robot/odom" in err and "--ego-topic" in err
    assert main([str(bag), "--ego-topic", "/robot/odom", "--cmd-topic", "/robot/cmd", "--out", str(tmp_path / "o")]) == 0
    assert "ego odometry /robot/odom (given)" in capsys.readouterr().out
    assert main([str(bag), "--ego-topic", "/nope", "--out", str(tmp_path / "o")]) == 2
    assert "'/nope' (--ego-topic) is not in the bag" in capsys.readouterr().err
    assert main([str(bag), "--ego-topic", "/robot/cmd", "--out", str(tmp_path / "o")]) == 2
    assert "is a geometry_msgs/msg/Twist, not a nav_msgs/msg/Odometry" in capsys.readouterr().err
    assert main([str(bag), "--cmd-topic", "/robot/odom", "--ego-topic", "/robot/odom", "--out", str(tmp_path)]) == 2
    assert ("is a nav_msgs/msg/Odometry, not a geometry_msgs/msg/Twist or a geometry_msgs/msg/TwistStamped"
            in capsys.readouterr().err)


def test_cli_bad_inputs_exit_non_zero_with_the_reason(tmp_path, capsys):
    assert main([str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    assert main([str(tmp_path / "other.npz"), "--out", str(tmp_path)]) == 2
    assert "not a limo-sim log: no t, u, v" in capsys.readouterr().err
    t, v, v_meas, u = plant_run(0.2, 1.1, DT, 5, v0=0.5)
    _write_npz(tmp_path / "short.npz", t, v, v_meas, u)
    assert main([str(tmp_path / "short.npz"), "--out", str(tmp_path)]) == 2
    assert "too few samples: 5 valid" in capsys.readouterr().err
    (tmp_path / "notabag").mkdir()
    assert main([str(tmp_path / "notabag"), "--out", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "identified.yaml").exists()


def test_window_options_select_the_ticks(tmp_path):
    t, v, v_meas, u = plant_run(0.2, 1.1, DT, 100, v0=0.5, seed=2)
    v_meas = v_meas.copy()
    v_meas[:30] = 0.5  # a frozen start (like limo-sim's pre-roll): not the plant
    log = _write_npz(tmp_path / "log.npz", t, v, v_meas, u)
    whole = identify(load_npz(log))
    assert abs(whole.tau / 0.2 - 1.0) > 0.02 or abs(whole.k / 1.1 - 1.0) > 0.02
    assert main([str(log), "--start", "3.0", "--out", str(tmp_path / "o")]) == 0
    p = yaml.safe_load((tmp_path / "o" / "identified.yaml").read_text())["safety_filter"]["ros__parameters"]
    assert p["tau"] == pytest.approx(0.2, rel=1e-9) and p["k"] == pytest.approx(1.1, rel=1e-9)


def test_fieller_interval_of_k_is_the_set_not_rejected():
    """k_ci = {k : |b - k(1 - a)| <= t * se(b - k(1 - a))}: check the boundary points and one either side."""
    from scipy import stats

    t, _, v_meas, u = plant_run(0.3, 1.2, DT, 40, v0=0.5, seed=9, noise=0.01)
    ident = identify(_run(t, v_meas, u))
    q = stats.t.ppf(0.975, ident.n - 2)
    cov = ident.cov

    def z(kk):
        var = cov[1, 1] + kk * kk * cov[0, 0] + 2 * kk * cov[0, 1]
        return abs(ident.b - kk * (1.0 - ident.a)) / math.sqrt(var)

    lo, hi = ident.k_ci
    assert z(lo) == pytest.approx(q, rel=1e-9) and z(hi) == pytest.approx(q, rel=1e-9)
    assert z(ident.k) == pytest.approx(0.0, abs=1e-12)
    width = hi - lo
    assert z(lo - 0.01 * width) > q and z(hi + 0.01 * width) > q and z(lo + 0.01 * width) < q

