"""The compiled real robot's row in closed loop on the simulated real robot (TruePlant: a command
delay, a second pole, stale odometry at its own rate) behind fronts braking to a stop, with a pushy
nominal (``u_max`` every tick through ``filter_command``): ``c <= 0`` at the samples and at 20
points per hold, and each run ends close behind the stopped front (docs/design.md section 10)."""

import numpy as np
import pytest

from safefilter import CruiseFilter, CruiseParams
from safefilter.cruise.params import FrontCar, Scenario
from safefilter.tools.simulation import simulate_law

BOX = dict(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
TOLD = CruiseParams(sampling="exact", alpha1=30.0, nominal="receding", u_min=0.0, u_max=0.4, T=30.0,
                    v_noise_bound=0.002, p_noise_bound=0.002, front_decel_max=1.5, input_delay_lo=0.0,
                    input_delay_hi=0.1, tau2_max=0.05, odom_latency_max=0.06, **BOX)

#: What the simulated robot does, per condition (drawn uniformly in these ranges).
CONDITIONS = {
    "command_delay": dict(cmd_delay=(0.02, 0.1)),
    "second_pole": dict(tau2=(0.01, 0.05)),
    "odometry_latency": dict(odom_latency=(0.02, 0.06)),
    "odometry_rate": dict(odom_rate=(50.0, 50.0), odom_latency=(0.01, 0.02), odom_jitter=(0.02, 0.02)),
    "all": dict(cmd_delay=(0.02, 0.1), tau2=(0.01, 0.05), odom_latency=(0.02, 0.06)),
    "front_braking": {},
}
RUNS = 6


class Pushy:
    """An external controller pushing ``u_max`` through ``CruiseFilter.filter_command``, with the
    odometry's age (the tick's time minus the stamp), for :func:`simulate_law`."""

    def __init__(self, params, mode):
        self.filter = CruiseFilter(params, mode=mode)
        self.u_max = params.u_max

    def step(self, t, stamp, p, v, p_f, v_f, a_f):
        r = self.filter.filter_command(self.u_max, p, v, p_f, v_f, a_f, age=t - stamp)
        return r.u, r.u_nom, r.status

    def parameter_box(self):
        return self.filter.parameter_box()


def scenario(condition, i, seed=0):
    """Run ``i`` of ``condition``: a plant of the box, a front braking at 0.3-1.5 m/s^2 to a stop."""
    rng = np.random.default_rng([seed, i, sorted(CONDITIONS).index(condition)])
    front = FrontCar(profile="braking", p0=rng.uniform(2.5, 6.0), v0=rng.uniform(0.05, 0.3),
                     t_brake=rng.uniform(2.0, 8.0), decel=rng.uniform(0.3, 1.5))
    robot = {name: float(rng.uniform(*span)) for name, span in CONDITIONS[condition].items()}
    return Scenario(params=TOLD, tau_hat=rng.uniform(BOX["tau_lo"], BOX["tau_hi"]),
                    k_hat=rng.uniform(BOX["k_lo"], BOX["k_hi"]), v0=0.5, front=front, v_noise=0.002, p_noise=0.002,
                    seed=int(rng.integers(2 ** 31)), **robot)


def run(sc, params=TOLD, mode="robust"):
    law = Pushy(params, mode)
    return simulate_law(sc, law, params), law.filter


@pytest.mark.parametrize("condition", sorted(CONDITIONS))
def test_no_crossing_and_not_stuck(condition):
    for i in range(RUNS):
        sc = scenario(condition, i)
        tr, f = run(sc)
        assert tr.max_c_between <= 0.0, (condition, i, tr.max_c_between)
        assert np.all(tr.u_nom == TOLD.u_max)
        # not stuck: it closes up on the stopped front to within a centimetre
        assert tr.v_f[-1] == 0.0 and tr.c[-1] > -0.01, (condition, i, tr.c[-1])
        assert f.real_row in ("bound", "outside")


#: Each condition at its worst, for the tight runs below.
WORST = {"command_delay": dict(cmd_delay=0.1), "second_pole": dict(tau2=0.05), "odometry_latency": dict(odom_latency=0.06),
         "all": dict(cmd_delay=0.1, tau2=0.05, odom_latency=0.06), "front_braking": {}}


@pytest.mark.parametrize("condition", sorted(WORST))
@pytest.mark.parametrize("t_brake", [10.0, 10.05])
def test_no_crossing_with_the_plant_at_the_box_s_worst_corner(condition, t_brake):
    """The plant ``(tau_hi, k_hi)``, no noise (the rows' margins are then their own), the front at
    0.3 m/s 2 m ahead braking at ``front_decel_max`` at a tick or inside a hold: the tight case."""
    sc = Scenario(params=TOLD, tau_hat=BOX["tau_hi"], k_hat=BOX["k_hi"], v0=0.3, **WORST[condition],
                  front=FrontCar(profile="braking", p0=2.0, v0=0.3, t_brake=t_brake, decel=1.5))
    tr, _f = run(sc)
    assert -0.01 < tr.max_c_between <= 0.0 and tr.c[-1] > -0.01


def test_the_adaptive_mode_s_learned_box_behind_braking_fronts():
    for i in range(RUNS):
        tr, f = run(scenario("front_braking", i), mode="adaptive")
        assert tr.max_c_between <= 0.0 and not f.model_falsified
        assert tr.c[-1] > -0.01


def test_the_rows_need_the_delay_they_are_told():
    """The plant at the box's worst corner following a front at 0.3 m/s that brakes at 1.5 m/s^2,
    100 ms of delay, no noise: rows told the delay keep ``c <= 0``; rows told none
    (``input_delay_hi = 0``) cross the line by about a centimetre."""
    sc = Scenario(params=TOLD, tau_hat=BOX["tau_hi"], k_hat=BOX["k_hi"], v0=0.3, cmd_delay=0.1,
                  front=FrontCar(profile="braking", p0=2.0, v0=0.3, t_brake=10.0, decel=1.5))
    assert run(sc)[0].max_c_between <= 0.0
    assert run(sc, TOLD.replace(input_delay_hi=0.0))[0].max_c_between > 0.005


def test_the_real_preset_holds_the_line_on_the_simulated_robot():
    from safefilter import preset

    params, mode = preset("real", T=TOLD.T, v_noise_bound=0.002, p_noise_bound=0.002)
    assert mode == "adaptive" and params.u_min == 0.0 and params.real_rows
    for i in range(2):
        tr, f = run(scenario("all", i), params, mode)
        assert tr.max_c_between <= 0.0 and tr.c[-1] > -0.01 and f.real_row in ("bound", "outside")


@pytest.fixture
def adversarial_delays(monkeypatch):
    """A robot whose every command has its own delay in ``[0, 0.1]`` s (the told interval), chosen
    against the ego: a rise comes into force at once, a fall after the whole 0.1 s."""
    from safefilter.cruise import true_plant

    send = true_plant.TruePlant.command

    def command(self, t, u):
        last = getattr(self, "_last_u", None)
        self.cmd_delay = 0.0 if last is None or u > last else 0.1
        self._last_u = u
        send(self, t, u)

    monkeypatch.setattr(true_plant.TruePlant, "command", command)


def test_no_crossing_when_every_command_has_its_own_delay(adversarial_delays):
    """The rows take each in-flight switch at its own worst end of the interval. Rows that give all
    of them one delay (the interval's worst single delay) cross here by 0.31 mm (up to 0.7 mm over
    the study's 170 plants, docs/realism.md)."""
    crossings = []
    for tau, k, front_v, gap, decel in [(0.45, 1.83, 0.13, 3.6, 1.03), (0.24, 1.56, 0.12, 3.2, 0.97),
                                        (0.49, 1.81, 0.24, 4.2, 0.76), (0.50, 1.98, 0.09, 5.1, 0.68)]:
        sc = Scenario(params=TOLD, tau_hat=tau, k_hat=k, v0=0.5, cmd_delay=0.05, v_noise=0.002, p_noise=0.002,
                      seed=3, front=FrontCar(profile="braking", p0=gap, v0=front_v, t_brake=5.0, decel=decel))
        tr, _f = run(sc)
        crossings.append(tr.max_c_between)
        assert tr.v_f[-1] == 0.0 and tr.c[-1] > -0.01
    assert max(crossings) <= 0.0, crossings
