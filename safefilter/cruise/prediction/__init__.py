"""The predictive nominal law: a receding-horizon version of the paper's Problem 1.

Each tick it plans the next ``horizon`` inputs (held over blocks of ticks) on the controller's
model, with ``U``, a constraint at every block end (``horizon_rows``) and the PMP law's value
function as terminal cost; its first input is ``u_nom``, which the mode's rows then project, so
safety does not rest on this layer. An unsolved horizon problem falls back to the PMP law for that
tick and is counted::

    from safefilter.cruise.prediction import HorizonPlanner
    planner = HorizonPlanner(params)
    u0, status = planner.solve(s, p, v, p_f, v_f, a_f)

The plan, its rows and schedules: docs/cruise.md ("The predictive plan"); the math and the proof
of recursive feasibility: docs/design.md, section 2.1.
"""

from __future__ import annotations

import numpy as np

from safefilter.cruise.params import CruiseParams
from safefilter.core.kernels import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.cruise.prediction import horizon as _hz
from safefilter.cruise.prediction import entry as _entry
from safefilter.cruise.prediction import work as _work
from safefilter.cruise.prediction.work import BLOCK_MAX, INPUTS_MAX

__all__ = ["HorizonPlanner", "INPUTS_MAX", "BLOCK_MAX", "OPTIMAL", "RELAXED", "INVALID_INPUT"]


class HorizonPlanner:
    """The horizon QP of :mod:`safefilter.cruise.prediction.horizon` for ``params`` (a :class:`CruiseParams`).

    ``horizon`` decision variables (1..16), ``block`` ticks (1..64) each, or with
    ``graded_blocks = g > 0`` ``g`` blocks of 1, 2, 4, .. ticks then blocks of ``block``;
    ``horizon``, ``block``, ``graded_blocks``, ``horizon_rows`` default to those of
    ``params``. The plan keeps ``c <= -params.horizon_margin`` (the QP's ``delta`` is
    ``delta + horizon_margin``).
    """

    def __init__(self, params: CruiseParams, horizon: int | None = None, block: int | None = None,
                 warm_start: bool = True, graded_blocks: int | None = None, horizon_rows: str | None = None):
        if not isinstance(params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(params).__name__}")
        for name, value, top in (("horizon", horizon, INPUTS_MAX), ("block", block, BLOCK_MAX),
                                 ("graded_blocks", graded_blocks, INPUTS_MAX)):
            least = 0 if name == "graded_blocks" else 1
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer))
                                      or not least <= value <= top):
                raise ValueError(f"{name} must be an integer in {least}..{top}, got {value!r}")
        changes = {name: int(value) for name, value in (("horizon", horizon), ("block", block),
                                                        ("graded_blocks", graded_blocks)) if value is not None}
        if horizon_rows is not None:
            changes["horizon_rows"] = horizon_rows
        self.params = params.replace(**changes) if changes else params
        self.work = _work.work_for(self.params, warm_start=bool(warm_start))

    def solve(self, s, p, v, p_f, v_f, a_f, tau=None, k=None, tau_rows=None, k_spread=0.0) -> tuple[float, int]:
        """Plan from this tick's measurements; ``(u_0, status)`` (``u_0`` NaN unless ``OPTIMAL``).

        ``tau, k`` default to the model of ``params``. ``tau_rows``: the lag of the ``lead`` and
        ``rate`` rows (default ``tau``; the filter passes its rows' largest lag);
        ``k_spread``: the width of the gain interval the first hold's cost is averaged over
        (``horizon_caution``; the filter passes the adaptive set's, 0 in the fixed modes)."""
        tau, k, tau_rows = self._model(tau, k, tau_rows)
        u0, status = _entry.solve_from_python(self.work, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
        return float(u0), int(status)

    def build(self, s, p, v, p_f, v_f, a_f, tau=None, k=None, tau_rows=None, k_spread=0.0):
        """Only build this tick's QP: copies of ``(H, f, G, h, block lengths)`` of
        ``min 1/2 u'Hu + f'u  s.t.  G u <= h`` (``U`` included as the last ``2n`` rows)."""
        tau, k, tau_rows = self._model(tau, k, tau_rows)
        _hz.build(self.work, tau, k, float(s), float(p), float(v), float(p_f), float(v_f), float(a_f), tau_rows,
                  float(k_spread))
        return tuple(np.array(x) for x in _work.problem(self.work))

    def _model(self, tau, k, tau_rows):
        tau = self.params.tau if tau is None else float(tau)
        k = self.params.k if k is None else float(k)
        return tau, k, tau if tau_rows is None else float(tau_rows)

    @property
    def plan(self) -> np.ndarray:
        """The last plan (one input per block), a copy."""
        return np.array(_work.plan(self.work))

    @property
    def warm_hits(self) -> int:
        """Problems solved from the previous tick's active set, without calling daqp."""
        return int(self.work[_work.WARM_HITS])

    @property
    def relaxed_count(self) -> int:
        """Horizon problems that were not solved (``RELAXED`` or ``INVALID_INPUT``) since construction."""
        return int(self.work[_work.RELAXED_COUNT])
