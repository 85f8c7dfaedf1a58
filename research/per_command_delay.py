"""`safefilter study` on a robot whose every command has its own delay (docs/realism.md, "A delay per command").

    python research/per_command_delay.py uniform 0.1 --preset real --plants 170 --v-noise 0.002 \
        --p-noise 0.002 --conditions front_braking_pushy --out OUT
    python research/per_command_delay.py against 0.1 ...    # a rise in force at once, a fall after 0.1 s

The study's simulated robot (`TruePlant`) keeps one `cmd_delay` per run; here each command sent
gets its own, uniform in `[0, HI]` or chosen against the ego (the worst switch times for its
progress), kept in order (`HI <= dt`). Every run is put on the true plant (a delay of at least
0.05 s), so the braking-front conditions get the per-command delay too. The arguments after `HI`
are `safefilter study`'s.
"""

import sys

import numpy as np

from safefilter.cruise import true_plant
from safefilter.tools import study

_send = true_plant.TruePlant.command
_draw = study.draw_scenario


def uniform(hi):
    def command(self, t, u):
        if getattr(self, "_delay_rng", None) is None:  # one stream per plant, the same in every process
            self._delay_rng = np.random.default_rng(int(abs(self.tau * 1e6 + self.k * 1e3)) % (2**31))
        self.cmd_delay = float(self._delay_rng.uniform(0.0, hi))
        _send(self, t, u)
    return command


def against(hi):
    def command(self, t, u):
        last = getattr(self, "_last_u", None)
        self.cmd_delay = 0.0 if last is None or u > last else hi
        self._last_u = u
        _send(self, t, u)
    return command


def on_the_true_plant(config, i, condition="ideal"):
    sc = _draw(config, i, condition)
    return sc.replace(cmd_delay=max(sc.cmd_delay, 0.05))


def install(policy, hi):
    true_plant.TruePlant.command = {"uniform": uniform, "against": against}[policy](hi)
    study.draw_scenario = on_the_true_plant


if __name__ == "__main__":
    if any(arg.startswith("--jobs") for arg in sys.argv):
        sys.exit("per_command_delay.py: no --jobs (the patched plant lives in this process only)")
    install(sys.argv[1], float(sys.argv[2]))
    from safefilter import cli

    sys.exit(cli.main(["study", "--jobs", "1"] + sys.argv[3:]))
