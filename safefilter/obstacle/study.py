"""The study: the obstacle filter against nav2 collision monitor's models on random worlds (docs/obstacle.md).

Three nominal drivers: ``goal`` (go to the goal through clutter: an A* path on the static map
followed by pure pursuit, as nav2's planner and controller would), ``teleop`` (drive straight at a wall or a corner at full speed, a new target every
5 s), ``random`` (a random command every second). Safety layers: ``filter`` (this package),
``approach`` and ``stop_slowdown`` (:mod:`.baselines`), ``none``. Per run: collisions of the
true footprint (checked ``checks_per_hold`` times per hold), time to goal, deadlock (``goal``:
no 0.05 m of progress in 10 s), the mean command change ``|u - u_nom|``.

``safefilter obstacle-study --worlds 20`` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safefilter.obstacle.baselines import Approach, StopSlowdown
from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams
from safefilter.obstacle.world import World, random_world

DRIVERS = ("goal", "teleop", "random", "direct", "tight")
#: Drivers with a goal (time to goal and deadlocks are reported for them).
GOAL_DRIVERS = ("goal", "direct", "tight")
#: The planner's clearance from walls for ``goal`` and for ``tight`` (a costmap inflated little more than the
#: footprint's circumscribed radius, 0.196 m).
INFLATION = {"goal": 0.4, "tight": 0.25}
LAYERS = ("filter", "approach", "stop_slowdown", "none")
GOAL_TOLERANCE = 0.25
DEADLOCK_TIME = 10.0
DEADLOCK_PROGRESS = 0.05


@dataclass
class RunResult:
    layer: str
    driver: str
    world: int
    collided: bool
    reached: bool
    time_to_goal: float  # inf if not reached
    deadlock: bool
    command_change: float  # mean |u - u_nom| per tick
    relaxed: int  # ticks the filter answered RELAXED
    fallbacks: int  # ticks the filter stopped for bad input (a stale scan, too many invalid beams)
    kind: str = ""  # the world's kind (random_world)
    static_collision: bool = False  # the footprint touched a static obstacle (collided: any, the moving disc too)


def _wrap(angle):
    return math.atan2(math.sin(angle), math.cos(angle))


class GoalDriver:
    """nav2's stand-in: an A* path on the static map (``inflation`` from walls) followed by pure pursuit,
    blind to the footprint's corners. As nav2's planner does with its obstacle layer, it replans with the
    obstacles the last scan shows when the robot made no ``DEADLOCK_PROGRESS`` for ``replan_after`` s."""

    def __init__(self, params: ObstacleParams, world: World, inflation: float = 0.4, replan_after: float = 2.0):
        self.params, self.world, self.inflation, self.replan_after = params, world, inflation, replan_after
        self.follow = self._plan(world.start, None)
        self._best, self._since = math.inf, 0.0

    def _plan(self, start, seen):
        from safefilter.obstacle.planner import PurePursuit, plan

        path = None
        # as nav2's costmap: the inflation is a preference; a narrower passage before none (the footprint's
        # circumscribed radius is 0.196 m)
        for clearance in sorted({self.inflation, min(self.inflation, 0.3), 0.22}, reverse=True):
            path = plan(self.world, start, self.world.goal, clearance, seen=seen)
            if path is not None:
                break
        if path is None:  # no path at all: straight at the goal, sampled finely for pure pursuit
            path = np.linspace(start[:2], self.world.goal, 60)
        return PurePursuit(path, self.params.v_max, self.params.omega_max)

    def __call__(self, emulator: Emulator, rng):
        x, y, theta = emulator.pose
        distance = math.hypot(x - self.world.goal[0], y - self.world.goal[1])
        if distance < self._best - DEADLOCK_PROGRESS:
            self._best, self._since = distance, emulator.time
        elif emulator.time - self._since >= self.replan_after and self.replan_after > 0.0:
            points = emulator.scan_points()  # base frame now: into the world
            c, s = math.cos(theta), math.sin(theta)
            seen = np.column_stack([x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]])
            self.follow = self._plan((x, y), seen)
            self._since = emulator.time
        return self.follow(x, y, theta)


class DirectDriver:
    """Straight at the goal, no map (a go-to-goal script or a user steering at it): the heading controller of
    :class:`~safefilter.obstacle.planner.PurePursuit` with the goal as its target."""

    def __init__(self, params: ObstacleParams, world: World):
        from safefilter.obstacle.planner import PurePursuit

        self.follow = PurePursuit(np.array([world.goal]), params.v_max, params.omega_max)

    def __call__(self, emulator: Emulator, rng):
        return self.follow(*emulator.pose)


class TeleopDriver:
    """Full speed at a wall point or a room corner, a new one every 5 s."""

    def __init__(self, params: ObstacleParams, world: World, rng):
        self.params, self.world = params, world
        corners = np.concatenate([world.segments[:, :2], world.segments[:, 2:]])
        self.targets = corners
        self._target, self._until = None, -1.0

    def __call__(self, emulator: Emulator, rng):
        if emulator.time >= self._until:
            self._target = self.targets[int(rng.integers(len(self.targets)))]
            self._until = emulator.time + 5.0
        x, y, theta = emulator.pose
        error = _wrap(math.atan2(self._target[1] - y, self._target[0] - x) - theta)
        omega = float(np.clip(3.0 * error, -self.params.omega_max, self.params.omega_max))
        return (self.params.v_max if abs(error) < 0.4 else 0.1, omega)


class RandomDriver:
    def __init__(self, params: ObstacleParams):
        self.params, self._command, self._until = params, (0.0, 0.0), -1.0

    def __call__(self, emulator: Emulator, rng):
        if emulator.time >= self._until:
            p = self.params
            self._command = (float(rng.uniform(p.v_min, p.v_max)), float(rng.uniform(-p.omega_max, p.omega_max)))
            self._until = emulator.time + 1.0
        return self._command


#: The filter's moving-point detection in the study (``ObstacleParams.static_window``; 0: off).
STATIC_WINDOW = 1.0
#: The filter's two discs in the study (``look_ahead``, ``rear_look_ahead``; rear 0: one disc).
DISCS = (0.08, 0.08)


def filter_params(model: LimoModel, world: World, static_window: float = STATIC_WINDOW,
                  discs: tuple = DISCS) -> ObstacleParams:
    """The filter's parameters for the emulated robot: its bounds on the lag and the noise."""
    speed = max((disc.speed for disc in world.discs if disc.to is not None), default=0.0)
    return ObstacleParams(dt=model.dt, footprint=LIMO_FOOTPRINT, tau_min=model.tau_min, tau_max=model.tau_max,
                          range_noise=2.0 * model.range_noise, velocity_noise=model.velocity_noise,
                          obstacle_speed=speed, max_scan_age=model.scan_period + model.dt + 1e-6, margin=0.02,
                          static_window=static_window, look_ahead=discs[0], rear_look_ahead=discs[1])


def make_driver(driver: str, params: ObstacleParams, world: World, rng: np.random.Generator):
    """The nominal driver named ``driver`` (one of :data:`DRIVERS`): called as ``driver(emulator, rng)``, it
    gives ``(v, omega)``. ``rng`` is the teleop driver's choice of targets; the goal drivers need ``world.goal``."""
    if driver not in DRIVERS:
        raise ValueError(f"driver must be one of {', '.join(DRIVERS)}, got {driver!r}")
    if driver in GOAL_DRIVERS and world.goal is None:
        raise ValueError(f"driver {driver!r} needs a goal in the world")
    if driver in INFLATION:
        return GoalDriver(params, world, INFLATION[driver])
    if driver == "direct":
        return DirectDriver(params, world)
    if driver == "teleop":
        return TeleopDriver(params, world, rng)
    return RandomDriver(params)


def run(layer: str, driver: str, world: World, world_index: int, seed: int, model: LimoModel | None = None,
        duration: float = 25.0, goal_timeout: float = 60.0, trace: list | None = None) -> RunResult:
    """One run of ``layer`` with ``driver`` in ``world`` (the same ``seed``: the same noise and lag for every layer)."""
    from safefilter.obstacle.filter import ObstacleFilter

    model = model or LimoModel()
    rng = np.random.default_rng(seed)
    params = filter_params(model, world)
    outline = params.outline()
    emulator = Emulator(world, model, outline, np.random.default_rng(seed + 1))
    driver_rng = np.random.default_rng(seed + 2)
    nominal = make_driver(driver, params, world, rng)
    if driver in GOAL_DRIVERS:
        duration = goal_timeout
    safety = None
    if layer == "filter":
        safety = ObstacleFilter(params, sensor_pose=(model.sensor_x, 0.0, 0.0))
        scan = emulator.scan
        safety.set_scan_geometry(scan.angle_min, scan.angle_increment, len(scan.ranges), scan.range_min, scan.range_max)
    elif layer == "approach":
        safety = Approach(outline)
    elif layer == "stop_slowdown":
        safety = StopSlowdown(outline)
    change, ticks, relaxed, fallbacks = 0.0, 0, 0, 0
    best_distance, best_time = math.inf, 0.0
    reached, deadlock, time_to_goal = False, False, math.inf
    while emulator.time < duration - 1e-9:
        u_nom = nominal(emulator, driver_rng)
        if layer == "filter":
            scan = emulator.scan
            result = safety.filter(u_nom, emulator.measured_velocity(), scan.ranges, age=emulator.time - scan.stamp,
                                   motion=emulator.motion_since_scan(), scan_stamp=scan.stamp,
                                   scan_pose=emulator.scan_pose)
            u = result.u
            relaxed += result.status == 1
            fallbacks += result.status == 2
        elif safety is not None:
            u = safety.command(u_nom, emulator.scan_points(), emulator.measured_velocity())
        else:
            u = u_nom
        change += math.hypot(u[0] - u_nom[0], u[1] - u_nom[1])
        ticks += 1
        emulator.step(u)
        if trace is not None:
            trace.append((emulator.time, *emulator.pose, *u_nom, *u))
        if driver in GOAL_DRIVERS:
            distance = math.hypot(emulator.pose[0] - world.goal[0], emulator.pose[1] - world.goal[1])
            if distance < GOAL_TOLERANCE:
                reached, time_to_goal = True, emulator.time
                break
            if distance < best_distance - DEADLOCK_PROGRESS:
                best_distance, best_time = distance, emulator.time
            elif emulator.time - best_time >= DEADLOCK_TIME:
                deadlock = True
                break
    return RunResult(layer, driver, world_index, emulator.collided, reached, time_to_goal, deadlock,
                     change / max(ticks, 1), relaxed, fallbacks, world.kind, emulator.collided_static)


def check_names(layers, drivers) -> None:
    """``ValueError`` naming ``layers`` or ``drivers`` when one is not of :data:`LAYERS` / :data:`DRIVERS`."""
    for name, chosen, known in (("layers", layers, LAYERS), ("drivers", drivers, DRIVERS)):
        unknown = set(chosen) - set(known)
        if unknown:
            raise ValueError(f"unknown {name} {sorted(unknown)} (known: {', '.join(known)})")


def study(worlds: int = 10, seed: int = 0, layers=LAYERS, drivers=DRIVERS, model: LimoModel | None = None,
          progress=None, on_result=None, first: int = 0) -> list[RunResult]:
    """Every layer x driver on worlds ``first .. first + worlds - 1`` (the same worlds, noise and lag for every
    layer); ``on_result(result)`` after each run (e.g. to write it at once). ``ValueError`` for an unknown
    layer or driver, before any run."""
    check_names(layers, drivers)
    results = []
    for index in range(first, first + worlds):
        world = random_world(np.random.default_rng([seed, index]))
        for driver in drivers:
            # a run's seed does not depend on which other drivers run: a subset repeats the full study's runs
            d = DRIVERS.index(driver)
            for layer in layers:
                result = run(layer, driver, world, index, seed=1000 * index + 10 * d + 7919 * seed, model=model)
                results.append(result)
                if on_result is not None:
                    on_result(result)
            if progress is not None:
                progress(index, driver)
    return results


def load_runs(path) -> list[RunResult]:
    """The runs of a ``runs.csv`` written by ``safefilter obstacle-study --out``."""
    import csv

    kinds = {"layer": str, "driver": str, "world": int, "collided": lambda t: t == "True",
             "reached": lambda t: t == "True", "time_to_goal": float, "deadlock": lambda t: t == "True",
             "command_change": float, "relaxed": int, "fallbacks": int, "kind": str,
             "static_collision": lambda t: t == "True"}
    with open(path, newline="") as stream:
        return [RunResult(**{k: kinds[k](v) for k, v in row.items()}) for row in csv.DictReader(stream)]


def summarise(results: list[RunResult]) -> dict:
    """Per layer: runs, collisions, the mean command change per driver, and per goal driver (``GOAL_DRIVERS``)
    the runs, goals reached, the median time to goal (``inf`` for a goal not reached) and deadlocks."""
    table = {}
    for layer in dict.fromkeys(r.layer for r in results):
        mine = [r for r in results if r.layer == layer]
        goals = {}
        for driver in GOAL_DRIVERS:
            runs = [r for r in mine if r.driver == driver]
            if not runs:
                continue
            times = [r.time_to_goal for r in runs]
            reached = [t for t in times if math.isfinite(t)]
            goals[driver] = {"runs": len(runs), "reached": len(reached), "median_time_to_goal": float(np.median(times)),
                             "median_time_to_goal_reached": float(np.median(reached)) if reached else math.nan,
                             "deadlocks": sum(r.deadlock for r in runs)}
        table[layer] = {
            "runs": len(mine),
            "collision_runs": sum(r.collided for r in mine),
            "static_collision_runs": sum(r.static_collision for r in mine),
            "goal_drivers": goals,
            "command_change": {d: float(np.mean([r.command_change for r in mine if r.driver == d]))
                               for d in dict.fromkeys(r.driver for r in mine)},
            "relaxed_ticks": sum(r.relaxed for r in mine),
            "fallback_ticks": sum(r.fallbacks for r in mine),
        }
    return table


def time_ratio(results: list[RunResult], layer: str, baseline: str, driver: str) -> tuple[float, int]:
    """The median over the worlds where both reached the goal of ``baseline``'s time over ``layer``'s, and how
    many worlds that is (NaN, 0 if none)."""
    times = {(r.layer, r.world): r.time_to_goal for r in results if r.driver == driver}
    ratios = [times[(baseline, w)] / times[(layer, w)] for (name, w), t in times.items()
              if name == layer and math.isfinite(t) and math.isfinite(times.get((baseline, w), math.inf))]
    return (float(np.median(ratios)) if ratios else math.nan), len(ratios)


def format_summary(table: dict, results: list[RunResult] | None = None) -> str:
    drivers = [d for d in DRIVERS if any(d in row["command_change"] for row in table.values())]
    lines = ["| layer | runs | runs with a collision | of which with a static obstacle | mean |u - u_nom| "
             + " / ".join(drivers) + " |", "|---|---|---|---|---|"]
    for layer, row in table.items():
        change = " / ".join(f"{row['command_change'].get(d, math.nan):.3f}" for d in drivers)
        lines.append(f"| {layer} | {row['runs']} | {row['collision_runs']} | {row['static_collision_runs']} | {change} |")
    lines += ["", "| layer | goal driver | goal reached | median time to goal (s) | median over reached (s) | "
              "deadlocks | approach's time / this layer's (median, worlds both reached) |", "|---|---|---|---|---|---|---|"]
    for layer, row in table.items():
        for driver, goal in row["goal_drivers"].items():
            ratio = ""
            if results is not None and layer != "approach" and "approach" in table:
                value, count = time_ratio(results, layer, "approach", driver)
                ratio = f"{value:.2f} ({count})"
            lines.append(f"| {layer} | {driver} | {goal['reached']}/{goal['runs']} | {goal['median_time_to_goal']:.2f} | "
                         f"{goal['median_time_to_goal_reached']:.2f} | {goal['deadlocks']} | {ratio} |")
    kinds = [k for k in ("clutter", "corridor", "doorway", "moving") if any(r.kind == k for r in results or [])]
    if kinds:
        lines += ["", "| layer | " + " | ".join(f"{k}: collisions / deadlocks" for k in kinds) + " |",
                  "|---|" + "---|" * len(kinds)]
        for layer in table:
            cells = []
            for k in kinds:
                runs = [r for r in results if r.layer == layer and r.kind == k]
                cells.append(f"{sum(r.collided for r in runs)} / {sum(r.deadlock for r in runs)} ({len(runs)} runs)")
            lines.append(f"| {layer} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(args) -> int:
    """``safefilter obstacle-study``: run, print the summary, optionally write ``runs.csv`` and ``summary.md``."""
    import csv
    import dataclasses
    import sys
    from pathlib import Path

    layers = tuple(args.layers or LAYERS)
    drivers = tuple(args.drivers or DRIVERS)
    try:
        check_names(layers, drivers)
    except ValueError as exc:
        print(f"obstacle-study: {exc}", file=sys.stderr)
        return 2
    if args.summarise:
        results = load_runs(args.summarise)
    else:
        writer = stream = None
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            stream = open(out / "runs.csv", "w", newline="")
            writer = csv.DictWriter(stream, fieldnames=[f.name for f in dataclasses.fields(RunResult)])
            writer.writeheader()

        def write(result):
            if writer is not None:
                writer.writerow(dataclasses.asdict(result))
                stream.flush()

        try:
            results = study(args.worlds, args.seed, layers, drivers, first=args.first, on_result=write,
                            progress=lambda i, d: print(f"world {i} {d} done", file=sys.stderr, flush=True))
        finally:
            if stream is not None:
                stream.close()
    text = format_summary(summarise(results), results)
    print(text)
    if args.out and not args.summarise:
        (Path(args.out) / "summary.md").write_text(text)
    return 0
