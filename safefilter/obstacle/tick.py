"""The compiled scan reduction and tick of the obstacle filter (docs/design.md, "The planar obstacle filter").

``reduce_scan`` turns a scan into at most ``sectors`` points, the nearest to the
look-ahead point per sector of directions around it (with two discs, ``sectors / 2`` around
each of the two points); ``build_rows`` writes one row
``c * [n_x, l * n_y] @ u <= r - rho - (delta - relief) - extra - tau_max * max(n . w, 0)`` per point;
``tick`` does both and the projection (:func:`safefilter.core.kernels.project_into`).
Nothing allocates; nothing raises: bad data is a status.

The configuration is one float array (``CONFIG_*`` indices, :func:`pack_config`), the
beam directions one table ``(count, 2)`` (cos, sin of each beam's angle in the base
frame: :func:`beam_table`), so no trigonometry runs per beam.
"""

from __future__ import annotations

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core.kernels import INVALID_INPUT, M_MAX, OPTIMAL, RELAXED, project_feasible_planar_into, project_into
from safefilter.obstacle.escape import ESCAPE_HYSTERESIS, ESCAPE_SPEEDS, ESCAPE_TURNS, predicted_clearance
from safefilter.obstacle.params import ObstacleParams

# the configuration array
CONFIG_LOOK_AHEAD = 0
CONFIG_RHO = 1
CONFIG_DELTA = 2
CONFIG_C = 3
CONFIG_TAU_MAX = 4
CONFIG_SENSOR_X = 5
CONFIG_SENSOR_Y = 6
CONFIG_CUTOFF = 7
CONFIG_V_MIN = 8
CONFIG_V_MAX = 9
CONFIG_OMEGA_MAX = 10
CONFIG_MAX_INVALID = 11
CONFIG_SECTORS = 12
CONFIG_REAR = 13  #: the rear point's x in the base frame (-rear_look_ahead); used with CONFIG_DISCS = 2
CONFIG_RHO_REAR = 14
CONFIG_DISCS = 15  #: 1 or 2 points (discs); with 2, sectors / 2 per disc
CONFIG_OMEGA_SCALE = 16  #: the projection's metric: (v - v_nom)^2 + (omega_scale*(omega - omega_nom))^2
CONFIG_RELIEF = 17  #: M_MAX entries: per sector of a disc, the part of delta's sector term its row does not need
CONFIG_OBSTACLE_SPEED = CONFIG_RELIEF + M_MAX
CONFIG_ESCAPE_HORIZON = CONFIG_OBSTACLE_SPEED + 1  #: 0: no escape (escape.py)
CONFIG_MOVING_CUTOFF = CONFIG_ESCAPE_HORIZON + 1  #: the cutoff of a moving point (one the escape may need to see)
CONFIG_SIZE = CONFIG_MOVING_CUTOFF + 1

# the integer outputs of a tick (``info``)
INFO_ROWS = 0  #: rows built (sectors with a point within the cutoff)
INFO_INVALID = 1  #: beams that were NaN or below range_min
INFO_POINTS = 2  #: beams within the cutoff
INFO_REASON = 3  #: why the fallback was taken (REASON_*), 0 otherwise
#: 1 when no command kept every margin and the moving points' rows were relieved; 2: and the escape chose the
#: command; 3: every margin held and the escape chose the command (a moving point would have reached the robot)
INFO_MOVERS = 4
INFO_SIZE = 5

REASON_NONE = 0
REASON_COMMAND = 1  #: the nominal command or the measured velocity is not finite
REASON_SCAN = 2  #: too many invalid beams, or the scan's description (ranges, motion) is not finite
REASON_SIZES = 3  #: arrays of inconsistent sizes


def pack_config(params: ObstacleParams, sensor_x: float = 0.0, sensor_y: float = 0.0) -> np.ndarray:
    """The configuration array of :func:`tick` for ``params`` and a sensor at ``(sensor_x, sensor_y)``
    in the base frame (its yaw goes into :func:`beam_table`)."""
    derived = params.derived()
    config = np.empty(CONFIG_SIZE)
    config[CONFIG_LOOK_AHEAD] = params.look_ahead
    config[CONFIG_RHO] = derived.rho
    config[CONFIG_DELTA] = derived.delta
    config[CONFIG_C] = derived.c
    config[CONFIG_TAU_MAX] = params.tau_max
    config[CONFIG_SENSOR_X] = sensor_x
    config[CONFIG_SENSOR_Y] = sensor_y
    config[CONFIG_CUTOFF] = derived.cutoff
    config[CONFIG_V_MIN] = params.v_min
    config[CONFIG_V_MAX] = params.v_max
    config[CONFIG_OMEGA_MAX] = params.omega_max
    config[CONFIG_MAX_INVALID] = params.max_invalid_fraction
    config[CONFIG_SECTORS] = params.sectors
    config[CONFIG_REAR] = -params.rear_look_ahead
    config[CONFIG_RHO_REAR] = derived.rho_rear
    config[CONFIG_DISCS] = 2.0 if params.rear_look_ahead > 0.0 else 1.0
    config[CONFIG_OMEGA_SCALE] = params.omega_scale
    config[CONFIG_RELIEF:CONFIG_RELIEF + M_MAX] = 0.0
    config[CONFIG_RELIEF:CONFIG_RELIEF + len(derived.sector_relief)] = derived.sector_relief
    config[CONFIG_OBSTACLE_SPEED] = params.obstacle_speed
    config[CONFIG_ESCAPE_HORIZON] = params.escape_horizon
    config[CONFIG_MOVING_CUTOFF] = derived.moving_cutoff
    return config


def beam_table(angle_min: float, angle_increment: float, count: int, sensor_yaw: float = 0.0) -> np.ndarray:
    """``(count, 2)``: cos and sin of each beam's direction in the base frame."""
    angles = angle_min + angle_increment * np.arange(count) + sensor_yaw
    return np.ascontiguousarray(np.column_stack([np.cos(angles), np.sin(angles)]))


class Work:
    """The arrays one tick writes (allocated once)."""

    def __init__(self):
        self.best = np.empty((M_MAX, 4))  # per sector: r, d_x, d_y (from the look-ahead point), its extra margin
        self.G = np.empty((M_MAX, 2))
        self.h = np.empty(M_MAX)
        self.u = np.empty(2)
        self.slack = np.empty(M_MAX)
        self.dual = np.empty(M_MAX + 2)
        self.info = np.zeros(INFO_SIZE, dtype=np.int64)
        from safefilter.core.kernels import workspace

        self.fwork, self.iwork = workspace()


@_kernel_inline
def _sector(dx, dy, sectors):
    """The sector of direction ``(dx, dy)``: a pseudo-angle in [0, 4) (no trigonometry; monotone in
    the angle), ``sectors / 4`` per quadrant."""
    ax = abs(dx)
    ay = abs(dy)
    total = ax + ay
    if total == 0.0:
        return 0
    t = ay / total
    if dx >= 0.0:
        p = t if dy >= 0.0 else 4.0 - t
    else:
        p = 2.0 - t if dy >= 0.0 else 2.0 + t
    k = int(p * (sectors * 0.25))
    if k >= sectors:
        k = sectors - 1
    return k


@_kernel_inline
def _keep(best, k, d2, dx, dy, e):
    """Keep ``(dx, dy)`` in sector ``k`` if it is nearer, by ``r - e``: the key ``(r - e) |r - e|`` is monotone in
    ``r - e`` and is ``r^2`` itself when ``e = 0`` (no square root per beam)."""
    if e == 0.0:
        key = d2
    else:
        key = np.sqrt(d2) - e
        key = key * abs(key)
    if key < best[k, 0]:
        best[k, 0] = key
        best[k, 1] = dx
        best[k, 2] = dy
        best[k, 3] = e


@_kernel_inline
def _reduce_one(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox, oy, cutoff2, moving_cutoff2, sectors,
                best, extra):
    """One disc: each beam's point relative to the look-ahead point ``(ox, oy)`` is the sensor's origin there."""
    invalid = 0
    points = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if r != r or r < range_min:
            if r == -np.inf:
                r = range_min
            else:
                invalid += 1
                continue
        if r > range_max:
            continue
        # the beam's point, rotated into the base frame now, relative to the look-ahead point
        bx = r * beams[i, 0]
        by = r * beams[i, 1]
        dx = cos_yaw * bx + sin_yaw * by + ox
        dy = -sin_yaw * bx + cos_yaw * by + oy
        d2 = dx * dx + dy * dy
        if d2 > moving_cutoff2 or (d2 > cutoff2 and extra[i] == 0.0):  # moving_cutoff >= cutoff
            continue
        points += 1
        _keep(best, _sector(dx, dy, sectors), d2, dx, dy, extra[i])
    return invalid, points


@_kernel_inline
def _reduce_two(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox, ox_rear, oy, cutoff2, moving_cutoff2,
                per_disc, best, extra):
    """Two discs: sectors ``[0, per_disc)`` around the look-ahead point, ``[per_disc, 2 per_disc)`` around the rear one."""
    invalid = 0
    points = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if r != r or r < range_min:
            if r == -np.inf:
                r = range_min
            else:
                invalid += 1
                continue
        if r > range_max:
            continue
        bx = r * beams[i, 0]
        by = r * beams[i, 1]
        rx = cos_yaw * bx + sin_yaw * by
        dy = -sin_yaw * bx + cos_yaw * by + oy
        dx = rx + ox
        d2 = dx * dx + dy * dy
        near = False
        if d2 <= cutoff2 or (d2 <= moving_cutoff2 and extra[i] > 0.0):  # moving_cutoff >= cutoff
            near = True
            _keep(best, _sector(dx, dy, per_disc), d2, dx, dy, extra[i])
        dx = rx + ox_rear
        d2 = dx * dx + dy * dy
        if d2 <= cutoff2 or (d2 <= moving_cutoff2 and extra[i] > 0.0):
            near = True
            _keep(best, _sector(dx, dy, per_disc) + per_disc, d2, dx, dy, extra[i])
        points += near
    return invalid, points


@_kernel
def reduce_scan(ranges, beams, range_min, range_max, motion, config, best, info, extra):
    """The nearest point to the look-ahead point per sector; returns the sector count used.

    ``extra`` (count,): each beam's margin beyond ``delta`` (a moving point's, from
    :mod:`safefilter.obstacle.moving`; zeros: every point has ``delta``). "Nearest" is then the
    least ``r - extra`` (docs/design.md, section 11: the point moved ``extra`` toward the
    look-ahead point, the same sector); ``best[k, 3]`` keeps the chosen point's extra.

    ``ranges`` (count,), ``beams`` (count, 2) from :func:`beam_table`; ``motion = (dx, dy, dyaw)``:
    the base's pose now in the base frame of the scan's time (odometry), so the points are
    moved to now. ``best[k] = (r, d_x, d_y, extra)``, ``r = inf`` for an empty sector. NaN ranges and
    ranges below ``range_min`` are invalid (counted in ``info[INFO_INVALID]``); ``+inf`` and ranges
    above ``range_max`` are no return; ``-inf`` is an object nearer than ``range_min`` (REP 117).
    """
    sectors = int(config[CONFIG_SECTORS])
    for k in range(sectors):
        best[k, 0] = np.inf
    discs = int(config[CONFIG_DISCS])
    per_disc = sectors // discs
    l = config[CONFIG_LOOK_AHEAD]
    sx = config[CONFIG_SENSOR_X]
    sy = config[CONFIG_SENSOR_Y]
    cutoff2 = config[CONFIG_CUTOFF] * config[CONFIG_CUTOFF]
    moving_cutoff2 = config[CONFIG_MOVING_CUTOFF] * config[CONFIG_MOVING_CUTOFF]
    cos_yaw = np.cos(motion[2])
    sin_yaw = np.sin(motion[2])
    # the sensor's origin now, in the scan-time base frame, relative to the look-ahead point (and to the rear one)
    ox = cos_yaw * (sx - motion[0]) + sin_yaw * (sy - motion[1])
    oy = -sin_yaw * (sx - motion[0]) + cos_yaw * (sy - motion[1])
    ox_rear = ox - config[CONFIG_REAR]
    if discs == 1:
        invalid, points = _reduce_one(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox - l, oy, cutoff2,
                                      moving_cutoff2, sectors, best, extra)
    else:
        invalid, points = _reduce_two(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox - l, ox_rear, oy,
                                      cutoff2, moving_cutoff2, per_disc, best, extra)
    for k in range(sectors):
        if best[k, 0] < np.inf:
            best[k, 0] = np.sqrt(best[k, 1] * best[k, 1] + best[k, 2] * best[k, 2])
    info[INFO_INVALID] = invalid
    info[INFO_POINTS] = points
    return sectors


@_kernel
def build_rows(best, sectors, velocity, config, G, h):
    """One row per non-empty sector (docs/design.md): ``c * [n_x, l*n_y] @ u <= r - rho - (delta - relief_k)
    - tau_max * max(n_x v + l n_y omega, 0)`` with ``(v, omega) = velocity`` measured and ``relief_k``
    the sector's (narrower sectors need less of delta's sector term); returns the row count."""
    delta = config[CONFIG_DELTA]
    c = config[CONFIG_C]
    tau = config[CONFIG_TAU_MAX]
    per_disc = sectors // int(config[CONFIG_DISCS])
    rows = 0
    for k in range(sectors):
        # the front point (the look-ahead point) or the rear one: its x in the base frame and its disc
        if k < per_disc:
            l = config[CONFIG_LOOK_AHEAD]
            rho = config[CONFIG_RHO]
            relief = config[CONFIG_RELIEF + k]
        else:
            l = config[CONFIG_REAR]
            rho = config[CONFIG_RHO_REAR]
            relief = config[CONFIG_RELIEF + k - per_disc]
        r = best[k, 0]
        if r == np.inf:
            continue
        if r > 0.0:
            nx = best[k, 1] / r
            ny = best[k, 2] / r
        else:  # on the look-ahead point itself: any direction; straight ahead
            nx = 1.0
            ny = 0.0
        gx = nx
        gy = l * ny
        approach = gx * velocity[0] + gy * velocity[1]
        if approach < 0.0:
            approach = 0.0
        G[rows, 0] = c * gx
        G[rows, 1] = c * gy
        h[rows] = r - rho - (delta - relief) - best[k, 3] - tau * approach
        rows += 1
    return rows


@_kernel_inline
def _floor_moving(best, sectors, h, floor):
    """``h = max(h, floor)`` in the rows (in :func:`build_rows`' order) of moving points
    (``floor <= 0``): a row short of its margin by more than ``-floor`` asks only that much; no row
    is loosened beyond its own margin. Returns the largest shortfall ``-h`` of those rows before
    (0 when none falls short)."""
    row = 0
    worst = 0.0
    for k in range(sectors):
        if best[k, 0] == np.inf:
            continue
        if best[k, 3] > 0.0:
            if -h[row] > worst:
                worst = -h[row]
            if h[row] < floor:
                h[row] = floor
        row += 1
    return worst


@_kernel_inline
def _drop_short_moving(best, sectors, h):
    """The rows (in :func:`build_rows`' order) of moving points short of their margin: off
    (``h = inf``); the others, static or with margin to spare, stay."""
    row = 0
    for k in range(sectors):
        if best[k, 0] == np.inf:
            continue
        if best[k, 3] > 0.0 and h[row] < 0.0:
            h[row] = np.inf
        row += 1


@_kernel_inline
def _any_moving(best, sectors):
    """Whether a sector's point is a moving one (a pass over the sectors: the clearance is ten)."""
    for k in range(sectors):
        if best[k, 0] != np.inf and best[k, 3] > 0.0:
            return True
    return False


#: Bisection steps for the least relief of the moving points' rows (RELAXED ticks only).
RELIEF_STEPS = 12


@_kernel_inline
def _relieve_moving(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork):
    """No command keeps every margin: the least relief of the moving points' rows with which the
    static points' rows are kept. The short rows of moving points get ``h = max(h, floor)``, the
    lowest ``floor <= 0`` that makes the rows feasible, found by bisection (``floor = 0``: each only
    forbids closing in); the command of that relief. A row is never loosened beyond its margin, so a
    static point taken for a moving one (near a mover) keeps its own. Returns the status (``RELAXED``
    also when the static rows alone cannot be kept; :data:`ESCAPED` when :func:`_escape` then chose
    another command) or -1 when no moving point's row is short."""
    scale = config[CONFIG_OMEGA_SCALE]
    top = _floor_moving(best, sectors, h, 0.0)
    if top <= 0.0:
        return -1  # no moving point's row was short: h is as it was
    status = _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True)
    if status != OPTIMAL:
        # the static points' margins cannot be kept either: their least violation
        return _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale)
    lo, hi = -top, 0.0  # infeasible, feasible
    at_hi = True  # the rows and the command are those of the floor hi
    for _ in range(RELIEF_STEPS):
        mid = 0.5 * (lo + hi)
        build_rows(best, sectors, velocity, config, G, h)
        _floor_moving(best, sectors, h, mid)
        at_hi = _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True) == OPTIMAL
        if at_hi:
            hi = mid
        else:
            lo = mid
    if not at_hi:  # the last step was infeasible: back to the floor hi
        build_rows(best, sectors, velocity, config, G, h)
        _floor_moving(best, sectors, h, hi)
        status = _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale)
    if status == OPTIMAL and _escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual,
                                     fwork, iwork, True, hi):
        return ESCAPED
    return RELAXED if status == OPTIMAL else status


#: :func:`_relieve_moving`'s answer when the escape chose the command (the tick's status is RELAXED).
ESCAPED = 100


@_kernel_inline
def _escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork, relieved, floor):
    """Getting out of a moving obstacle's way (:mod:`safefilter.obstacle.escape`): a grid of nominal
    commands, each projected onto the rows, scored by the clearance from the moving points it keeps
    over ``escape_horizon``.

    - ``relieved`` (no command kept every margin; ``u`` is the relief's, at ``floor``): the trials
      keep the static points' rows and the moving points' rows with margin to spare, the short ones
      off; the one that keeps the most clearance, unless ``u`` keeps within ``ESCAPE_HYSTERESIS`` of it.
    - not ``relieved`` (every row holds): only when ``u``'s clearance is below 0 (a moving point would
      reach the robot). The trials keep every row; the one nearest the nominal whose clearance is not
      below 0, else the one that keeps the most.

    Returns whether it changed ``u`` (``u``, ``slack``, ``dual`` and the rows are then that command's;
    else as they came)."""
    horizon = config[CONFIG_ESCAPE_HORIZON]
    speed = config[CONFIG_OBSTACLE_SPEED]
    if not (horizon > 0.0 and speed > 0.0 and _any_moving(best, sectors)):
        return False
    discs = int(config[CONFIG_DISCS])
    per_disc = sectors // discs
    l, rear = config[CONFIG_LOOK_AHEAD], config[CONFIG_REAR]
    rho, rho_rear = config[CONFIG_RHO], config[CONFIG_RHO_REAR]
    tau = config[CONFIG_TAU_MAX]
    v, omega = velocity[0], velocity[1]
    now = predicted_clearance(u[0], u[1], v, omega, best, sectors, per_disc, l, rear, rho, rho_rear,
                              discs == 2, speed, tau, horizon)
    if now >= 0.0 and not relieved:
        return False
    if relieved:
        build_rows(best, sectors, velocity, config, G, h)
        _drop_short_moving(best, sectors, h)
    scale = config[CONFIG_OMEGA_SCALE]
    v_nom, omega_nom = u_nom[0], u_nom[1]
    v_lo, v_hi, omega_hi = lb[0], ub[0], ub[1]
    most = now + ESCAPE_HYSTERESIS
    nearest = np.inf  # the squared distance to the nominal of the nearest trial with clearance >= 0
    chosen = False
    v_chosen, omega_chosen = v_nom, omega_nom
    for i in range(ESCAPE_SPEEDS):
        for j in range(ESCAPE_TURNS):
            u_nom[0] = v_lo + (v_hi - v_lo) * i / (ESCAPE_SPEEDS - 1)
            u_nom[1] = omega_hi * (2.0 * j / (ESCAPE_TURNS - 1) - 1.0)
            if _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True) != OPTIMAL:
                continue
            score = predicted_clearance(u[0], u[1], v, omega, best, sectors, per_disc, l, rear, rho, rho_rear,
                                        discs == 2, speed, tau, horizon)
            if score >= 0.0 and not relieved:
                distance = (u[0] - v_nom) ** 2 + (scale * (u[1] - omega_nom)) ** 2
                if distance < nearest:
                    nearest = distance
                    chosen = True
                    v_chosen, omega_chosen = u_nom[0], u_nom[1]
            elif nearest == np.inf and score > most:
                most = score
                chosen = True
                v_chosen, omega_chosen = u_nom[0], u_nom[1]
    if relieved and not chosen:  # the relief's rows again
        build_rows(best, sectors, velocity, config, G, h)
        _floor_moving(best, sectors, h, floor)
    # the chosen command's projection again (or the one that came): u, slack and dual of one command
    u_nom[0], u_nom[1] = v_chosen, omega_chosen
    _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True)
    u_nom[0], u_nom[1] = v_nom, omega_nom
    return chosen


@_kernel
def _stop(config, u):
    u[0] = 0.0
    u[1] = 0.0
    if config[CONFIG_V_MIN] > 0.0:
        u[0] = config[CONFIG_V_MIN]
    if config[CONFIG_V_MAX] < 0.0:
        u[0] = config[CONFIG_V_MAX]


@_kernel_inline
def _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, feasible_only=False):
    """The projection in the metric ``(v - v_nom)^2 + (scale*(omega - omega_nom))^2``: the Euclidean
    one of ``z = (v, scale*omega)``, whose rows are ``G`` with the omega column over ``scale``. The
    rows are the same set, so the command meets them as before; ``u_nom`` and ``G`` are given back
    as they came (``G``'s omega column to rounding). ``feasible_only``: where the rows have no common
    point, RELAXED without the least-violating command (``project_feasible_planar_into``; the same
    OPTIMAL answers): the least violation of 64 rows costs milliseconds, and a RELAXED tick needs it
    only when the relief cannot be used."""
    omega_nom = u_nom[1]
    u_nom[1] = omega_nom * scale
    lb[1] *= scale
    ub[1] *= scale
    for j in range(rows):
        G[j, 1] /= scale
    if feasible_only:
        status = project_feasible_planar_into(u_nom, lb, ub, G[:rows], h[:rows], u, slack[:rows], dual[:rows + 2],
                                              fwork, iwork)
    else:
        status = project_into(u_nom, lb, ub, G[:rows], h[:rows], u, slack[:rows], dual[:rows + 2], fwork, iwork)
    for j in range(rows):
        G[j, 1] *= scale
    u_nom[1] = omega_nom
    lb[1] /= scale
    ub[1] /= scale
    u[1] /= scale
    return status


@_kernel
def tick(u_nom, velocity, ranges, beams, range_min, range_max, motion, config, lb, ub,
         best, G, h, u, slack, dual, fwork, iwork, info, extra):
    """Scan to rows to command: the status (OPTIMAL / RELAXED / INVALID_INPUT), ``u`` written,
    ``info`` (``INFO_*``) filled. ``lb, ub`` (2,) are the box (written here from ``config``).

    Bad data never raises: non-finite commands, velocity, motion or scan description, too
    many invalid beams, or inconsistent sizes give ``INVALID_INPUT`` and the stop (with
    ``info[INFO_REASON]``)."""
    info[INFO_ROWS] = 0
    info[INFO_INVALID] = 0
    info[INFO_POINTS] = 0
    info[INFO_REASON] = REASON_NONE
    sectors = int(config[CONFIG_SECTORS]) if config.shape[0] >= CONFIG_SIZE else 0
    if (config.shape[0] < CONFIG_SIZE or u.shape[0] != 2 or u_nom.shape[0] != 2 or velocity.shape[0] != 2
            or motion.shape[0] != 3 or beams.shape[0] != ranges.shape[0] or beams.shape[1] != 2
            or extra.shape[0] != ranges.shape[0]
            or sectors < 1 or sectors > M_MAX or best.shape[0] < sectors or best.shape[1] < 4 or G.shape[0] < sectors
            or h.shape[0] < sectors or slack.shape[0] < sectors or dual.shape[0] < sectors + 2
            or lb.shape[0] != 2 or ub.shape[0] != 2 or info.shape[0] < INFO_SIZE):
        info[INFO_REASON] = REASON_SIZES
        if u.shape[0] == 2 and config.shape[0] >= CONFIG_SIZE:
            _stop(config, u)
        return INVALID_INPUT
    info[INFO_MOVERS] = 0
    finite = np.isfinite(u_nom[0]) and np.isfinite(u_nom[1]) and np.isfinite(velocity[0]) and np.isfinite(velocity[1])
    if not finite:
        info[INFO_REASON] = REASON_COMMAND
        _stop(config, u)
        return INVALID_INPUT
    if not (np.isfinite(motion[0]) and np.isfinite(motion[1]) and np.isfinite(motion[2])
            and np.isfinite(range_min) and range_max == range_max and range_min >= 0.0):
        info[INFO_REASON] = REASON_SCAN
        _stop(config, u)
        return INVALID_INPUT
    reduce_scan(ranges, beams, range_min, range_max, motion, config, best, info, extra)
    count = ranges.shape[0]
    if count == 0 or info[INFO_INVALID] > config[CONFIG_MAX_INVALID] * count:
        info[INFO_REASON] = REASON_SCAN
        _stop(config, u)
        return INVALID_INPUT
    rows = build_rows(best, sectors, velocity, config, G, h)
    info[INFO_ROWS] = rows
    lb[0] = config[CONFIG_V_MIN]
    ub[0] = config[CONFIG_V_MAX]
    lb[1] = -config[CONFIG_OMEGA_MAX]
    ub[1] = config[CONFIG_OMEGA_MAX]
    # the rows' common point if there is one; the least violation only if the relief below cannot be used
    status = _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, config[CONFIG_OMEGA_SCALE],
                             True)
    if status == OPTIMAL:
        if _escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork, False, 0.0):
            info[INFO_MOVERS] = 3
    elif status == RELAXED:
        # No command keeps every margin. The least-violating one may trade a static obstacle's
        # margin for a moving one's (back into a wall, away from a disc): never. The moving
        # points' rows give up the least they must for the static ones to hold (section 11).
        relieved = _relieve_moving(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual,
                                   fwork, iwork)
        if relieved >= 0:
            info[INFO_MOVERS] = 1
            if relieved == ESCAPED:
                info[INFO_MOVERS] = 2
                relieved = RELAXED
            status = relieved
        else:  # no moving point's row falls short: the least-violating command of all rows
            status = _project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork,
                                     config[CONFIG_OMEGA_SCALE])
    if status == INVALID_INPUT:
        info[INFO_REASON] = REASON_COMMAND
        _stop(config, u)
    return status
