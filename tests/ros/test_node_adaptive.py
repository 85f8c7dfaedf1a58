"""The node logic in ``adaptive`` mode: the learned box in the diagnostics, falsification as ERROR with
the fallback, reset_model, and no sample across ticks that did not go through the filter."""

import math

import pytest

from safefilter import PAPER
from safefilter.names import ERROR, INVALID_INPUT, OK, WARN
from safefilter.ros.config import NodeConfig
from safefilter.ros.logic import SafetyLogic
from safefilter.cruise.plant import zoh_step

S = 1_000_000_000
DT = PAPER.params.dt
DT_NS = int(round(DT * S))
PRIOR = {"tau_lo": 0.05, "tau_hi": 0.5, "k_lo": 0.8, "k_hi": 2.0}


def _adaptive(**extra):
    lg = SafetyLogic(NodeConfig.from_values({"mode": "adaptive", "sampling": "exact", "u_min": 0.0, **PRIOR, **extra}))
    lg.request_arm(True)
    return lg


def run(lg, plant, ticks, front_down=(), t0=0, state=(0.0, 0.5), p_f0=4.0, v_f=0.2):
    """Lockstep closed loop of the logic on the exact plant; ``front_down``: ticks without front odometry."""
    p, v = state
    outs = []
    for i in range(ticks):
        t = t0 + i * DT_NS
        lg.on_ego(p, v, t, t)
        if i not in front_down:
            lg.on_front(p_f0 + v_f * (t * 1e-9), v_f, t, t)
        out = lg.tick(t)
        outs.append(out)
        p, v = zoh_step(p, v, out.u, DT, *plant)
    return outs, (p, v)


def test_diagnostics_carry_the_learned_box_that_holds_the_plant_and_shrinks():
    plant = (0.1, 1.4)
    lg = _adaptive()
    outs, _ = run(lg, plant, 60)
    assert all(o.level in (OK,) for o in outs)
    last = outs[-1].values
    assert last["tau_lo"] <= plant[0] <= last["tau_hi"] and last["k_lo"] <= plant[1] <= last["k_hi"]
    assert last["k_hi"] - last["k_lo"] < 0.1 * (PRIOR["k_hi"] - PRIOR["k_lo"])
    assert last["model_falsified"] is False
    assert last["tau_lo"] <= last["tau_est"] <= last["tau_hi"] and last["k_lo"] <= last["k_est"] <= last["k_hi"]
    first = outs[0].values  # nothing learned yet: the prior
    assert (first["tau_lo"], first["tau_hi"], first["k_lo"], first["k_hi"]) == pytest.approx(
        (PRIOR["tau_lo"], PRIOR["tau_hi"], PRIOR["k_lo"], PRIOR["k_hi"]))


@pytest.mark.parametrize("falsify_after", [1, 3])
def test_a_plant_outside_the_prior_is_falsified_error_fallback_then_reset_model(falsify_after):
    lg = _adaptive(fallback_command=0.0, falsify_after=falsify_after)
    outs, state = run(lg, (0.1, 3.0), 50)
    flagged = [i for i, o in enumerate(outs) if o.values.get("model_falsified")]
    assert flagged, "k = 3 outside k_hi = 2 was never flagged"
    first = flagged[0]
    assert all(outs[i].level == ERROR and outs[i].u == 0.0 for i in range(first, len(outs)))
    assert "falsified" in outs[first].message
    # before it, falsify_after - 1 inconsistent samples were dropped as outliers, each an ERROR tick
    # with the fallback, the others the filter's own commands
    dropped = [i for i in range(first) if outs[i].level == ERROR]
    assert len(dropped) == falsify_after - 1
    assert all("sample dropped" in outs[i].message and outs[i].u == 0.0 for i in dropped)
    assert outs[first].values["rejected_samples"] == falsify_after
    # reset_model: learning starts again from the prior, the commands are the filter's again
    assert "prior box" in lg.reset_model()
    t = 50 * DT_NS
    lg.on_ego(state[0], state[1], t, t)
    lg.on_front(4.0 + 0.2 * t * 1e-9, 0.2, t, t)
    out = lg.tick(t)
    assert out.level == OK and out.values["model_falsified"] is False


def test_no_sample_spans_ticks_that_did_not_go_through_the_filter():
    """During a front dropout the fallback (0) is sent and the filter is not called; the first tick
    after it must not read the drop in speed as the answer of the plant to the command before it
    (that would exclude the true plant, or falsify it)."""
    plant = (0.1, 1.4)
    lg = _adaptive(fallback_command=0.0)
    outs, _ = run(lg, plant, 70, front_down=range(20, 36))
    # stale after input_timeout = 0.5 s: the fallback from tick 26 until the front returns at 36
    assert [o.level for o in outs[26:36]] == [ERROR] * 10 and all(o.u == 0.0 for o in outs[26:36])
    assert all(o.values.get("model_falsified") is False for o in outs[36:])
    last = outs[-1].values
    assert last["tau_lo"] <= plant[0] <= last["tau_hi"] and last["k_lo"] <= plant[1] <= last["k_hi"]


def test_inactive_filter_learns_from_the_nominal_it_passes_through():
    plant = (0.1, 1.4)
    lg = _adaptive(active=False, u_max=0.4)
    outs, _ = run(lg, plant, 40, p_f0=1.6)  # close: the filter would brake, the nominal goes out
    assert all(o.message == "filter inactive" for o in outs)
    last = outs[-1].values
    assert last["model_falsified"] is False
    assert last["k_lo"] <= plant[1] <= last["k_hi"]


def test_reset_model_is_a_no_op_outside_adaptive_mode():
    lg = SafetyLogic(NodeConfig.from_values({"mode": "robust", **PRIOR}))
    assert "nothing to reset" in lg.reset_model()
    assert math.isfinite(lg.tick(0).u)


def test_one_odometry_outlier_is_dropped_with_the_fallback_and_learning_goes_on():
    """A single wild speed (an odometry glitch) no plant of the set explains: that tick sends the
    fallback with ERROR and says why, the set is kept, the next ticks are the filter's again."""
    plant = (0.1, 1.4)
    lg = _adaptive(fallback_command=0.0, falsify_after=3)
    outs, state = run(lg, plant, 30)
    box = tuple(outs[-1].values[n] for n in ("tau_lo", "tau_hi", "k_lo", "k_hi"))
    t = 30 * DT_NS
    lg.on_ego(state[0], 40.0, t, t)  # 40 m/s from a LIMO
    lg.on_front(4.0 + 0.2 * t * 1e-9, 0.2, t, t)
    glitch = lg.tick(t)
    assert glitch.level == ERROR and glitch.u == 0.0 and "sample dropped" in glitch.message
    assert glitch.values["rejected_samples"] == 1 and glitch.values["model_falsified"] is False
    p, v = zoh_step(*state, 0.0, DT, *plant)
    after, _ = run(lg, plant, 20, t0=t + DT_NS, state=(p, v))
    assert all(o.level == OK for o in after)
    assert after[0].values["model_falsified"] is False and after[-1].values["rejected_samples"] == 1
    learned = tuple(after[-1].values[n] for n in ("tau_lo", "tau_hi", "k_lo", "k_hi"))
    # learning went on from the kept set: no wider than before the glitch (to the box's outward rounding)
    assert learned[1] - learned[0] <= (box[1] - box[0]) * (1 + 1e-9) + 1e-15
    assert learned[3] - learned[2] <= (box[3] - box[2]) * (1 + 1e-9) + 1e-15
    assert learned[0] <= plant[0] <= learned[1] and learned[2] <= plant[1] <= learned[3]


@pytest.mark.parametrize("plant", [(0.1, 1.4), (0.45, 0.9), (0.06, 1.95)])
def test_the_shipped_adaptive_config_learns_and_keeps_the_gap(plant):
    """config/limo_adaptive.yaml as the node reads it: a plant inside its prior box, odometry noise
    within its bounds; every tick the filter's own command (OK), the true gap kept at every tick
    and inside every hold, the plant inside the learned box, the plan solved every tick."""
    from pathlib import Path

    import numpy as np
    import yaml

    path = Path(__file__).resolve().parents[2] / "config" / "limo_adaptive.yaml"
    values = yaml.safe_load(path.read_text())["safety_filter"]["ros__parameters"]
    lg = SafetyLogic(NodeConfig.from_values(values))
    params = lg.config.params
    assert (lg.config.mode, params.sampling, params.nominal) == ("adaptive", "exact", "predictive")
    lg.request_arm(True)
    rng = np.random.default_rng(3)
    p, v, v_f, p_f0 = 0.0, 0.5, 0.2, 4.0
    sigma = np.arange(1, 20) / 20 * DT
    for i in range(150):
        t = i * DT_NS
        p_f = p_f0 + v_f * (t * 1e-9)
        assert params.delta - params.xi * (p_f - p) <= 1e-9, (i, p_f - p)
        lg.on_ego(p + rng.uniform(-0.002, 0.002), v + rng.uniform(-0.002, 0.002), t, t)
        lg.on_front(p_f, v_f, t, t)
        out = lg.tick(t)
        assert out.level == OK, (i, out.message)
        inside, _ = zoh_step(p, v, out.u, sigma, *plant)
        assert np.all(params.delta - params.xi * (p_f + v_f * sigma - inside) <= 1e-9), i
        p, v = zoh_step(p, v, out.u, DT, *plant)
    last = out.values
    assert last["tau_lo"] <= plant[0] <= last["tau_hi"] and last["k_lo"] <= plant[1] <= last["k_hi"]
    assert last["horizon_fallbacks"] == 0 and last["rejected_samples"] == 0


def _run_delayed(lg, plant, ticks, p_f0=4.0, v_f=0.2):
    """As :func:`run`, the command in force one tick late (a 100 ms delay: not the model's plant)."""
    p, v, u_prev = 0.0, 0.5, 0.5 / plant[1]
    outs = []
    for i in range(ticks):
        t = i * DT_NS
        lg.on_ego(p, v, t, t)
        lg.on_front(p_f0 + v_f * (t * 1e-9), v_f, t, t)
        out = lg.tick(t)
        outs.append(out)
        p, v = zoh_step(p, v, u_prev, DT, *plant)
        u_prev = out.u
    return outs


def test_diagnostics_say_what_bound_would_have_covered_a_falsification():
    lg = _adaptive(fallback_command=0.0)
    outs = _run_delayed(lg, (0.1, 1.4), 60)
    first = next(i for i, o in enumerate(outs) if o.values.get("model_falsified"))
    assert outs[first].level == ERROR and outs[first].u == 0.0
    needed = outs[first].values["v_disturbance_needed"]
    assert needed > 0.0 and f"{needed:.3g} m/s would have covered" in outs[first].message
    assert outs[first - 1].values["v_disturbance_needed"] == 0.0  # nothing needed before it
    assert all(o.values["model_recoveries"] == 0 and o.values["v_disturbance_bound"] == 0.0 for o in outs)


def test_a_falsified_model_relearns_with_a_larger_bound_keeps_commanding_and_says_so():
    lg = _adaptive(fallback_command=0.0, falsify_recovery="relearn", v_disturbance_max=1.0)
    outs = _run_delayed(lg, (0.1, 1.4), 80)
    recovered = [i for i, o in enumerate(outs) if "learning again" in o.message]
    assert recovered, "the delayed plant falsifies the model; relearn must recover"
    first = outs[recovered[0]]
    assert first.level == WARN and first.status != INVALID_INPUT and first.values["model_recoveries"] == 1
    assert first.values["v_disturbance_bound"] >= 2.0 * first.values["v_disturbance_needed"] > 0.0
    assert first.values["model_falsified"] is False
    # the prior box again, learned from the next tick on
    assert (first.values["tau_lo"], first.values["tau_hi"], first.values["k_lo"], first.values["k_hi"]) == \
        pytest.approx(tuple(PRIOR.values()))
    # a WARN once per recovery, not every tick; never a falsified model; the end is not the fallback
    assert len(recovered) == outs[-1].values["model_recoveries"]
    assert not any(o.values.get("model_falsified") for o in outs)
    assert outs[-1].level == OK and outs[-1].u > 0.0


def test_diagnostics_count_the_samples_taken_and_those_skipped_for_their_stamps():
    """With the real robot's rows the age comes from the odometry's stamp: odometry stamped in step
    with the tick is learned from; odometry whose age jumps (its own rate) is not, and says so."""
    real = dict(front_decel_max=1.5, input_delay_hi=0.1, odom_latency_max=0.06, v_noise_bound=0.002,
                p_noise_bound=0.002)

    def last_values(lags_ns):
        lg = _adaptive(**real)
        p, v = 0.0, 0.3
        for i, lag in enumerate(lags_ns):
            t = i * DT_NS
            lg.on_ego(p, v, t - lag, t)
            lg.on_front(4.0 + 0.3 * (t * 1e-9), 0.3, t, t)
            out = lg.tick(t)
            p, v = zoh_step(p, v, out.u, DT, 0.1, 1.4)
        return out.values

    steady = last_values([30_000_000] * 20)
    assert steady["learned_samples"] == 19 and steady["skipped_samples"] == 0
    jumping = last_values([20_000_000, 40_000_000] * 10)
    assert jumping["learned_samples"] == 0 and jumping["skipped_samples"] == 19
