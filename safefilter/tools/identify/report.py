"""What ``safefilter identify`` prints and writes, and its command line (see :mod:`safefilter.tools.identify`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from safefilter.tools.identify.data import DEFAULT_PRIOR, IdentificationError, Run, load_run
from safefilter.tools.identify.fit import Identification, identify


def _box_for_params(ident: Identification):
    """The robust box written to the parameters: set membership when a noise bound was given, else the 95% intervals."""
    if ident.box is not None:
        return ident.box, f"set-membership box for noise bound {ident.noise_bound:g} m/s"
    return (*ident.tau_ci, *ident.k_ci), "95% intervals of the least-squares fit (no --noise-bound given)"


def real_robot_bounds(run: Run, noise_bound: float | None, prior=DEFAULT_PRIOR) -> dict:
    """The real robot's bounds (:mod:`safefilter.tools.identify.bounds`), each the run's own times
    :data:`~safefilter.tools.identify.bounds.MARGIN`: ``input_delay`` [s] (fit over a grid of delays),
    ``v_disturbance_bound`` [m/s per hold] (the least that keeps the undelayed first-order set
    non-empty for the noise bound ``v_noise_bound``; needs one), ``v_noise_bound_equivalent`` (the noise bound that
    covers the noise and that disturbance in today's slab ``(1 + a)*W``, for ``a >= exp(-dt/tau_lo)``),
    and from the odometry's stamps ``odom_latency_max``, ``odom_jitter`` (when the input has them)."""
    from safefilter.tools.identify.bounds import MARGIN, disturbance_bound, fit_delay

    out = {}
    fit = fit_delay(run)
    out["input_delay"] = MARGIN * fit.delay
    if noise_bound is not None:
        w = disturbance_bound(run, noise_bound, prior)
        out["v_noise_bound"] = float(noise_bound)  # the W the disturbance bound goes with
        out["v_disturbance_bound"] = MARGIN * w
        a_lo = math.exp(-run.dt / prior[0])
        out["v_noise_bound_equivalent"] = noise_bound + MARGIN * w / (1.0 + a_lo)
    if run.odom_timing is not None:
        out["odom_latency_max"] = MARGIN * run.odom_timing["odom_latency_max"]
        out["odom_jitter"] = run.odom_timing["odom_jitter"]
    return out


def write_params_yaml(ident: Identification, path, source: str = "", bounds: dict | None = None) -> Path:
    """``safety_filter: ros__parameters: {tau, k, tau_lo, tau_hi, k_lo, k_hi}`` (``--params-file`` form).

    ``tau, k``: the least-squares estimate, clipped into the box (the robust rows and the
    nominal model then describe the same set of plants). With ``bounds`` holding a disturbance
    bound, also ``v_noise_bound`` and ``v_disturbance_bound``: adaptive mode's slabs for the robot.
    """
    (tau_lo, tau_hi, k_lo, k_hi), what = _box_for_params(ident)
    tau = min(max(ident.tau, tau_lo), tau_hi)
    k = min(max(ident.k, k_lo), k_hi)
    lines = [
        "# Written by `safefilter identify`: the ego plant identified from",
        f"#   {source}" if source else "#   (a recorded run)",
        f"# {ident.n} ticks of dt = {ident.dt:g} s. tau, k: least squares; tau_lo..k_hi: {what}.",
        "# Use: safefilter node --ros-args --params-file config/limo.yaml --params-file THIS -p mode:=robust",
        "safety_filter:",
        "  ros__parameters:",
    ]
    for name, value in (("tau", tau), ("k", k), ("tau_lo", tau_lo), ("tau_hi", tau_hi), ("k_lo", k_lo),
                        ("k_hi", k_hi)):
        lines.append(f"    {name}: {float(value)!r}")
    if bounds and "v_disturbance_bound" in bounds:
        # the node's own parameters: adaptive mode's slabs, |v+ - a*v - b*u| <= (1 + a)*W + w (design.md 6.1)
        lines += ["    # adaptive mode: the noise bound W the disturbance bound was found for, and that bound",
                  f"    v_noise_bound: {float(bounds['v_noise_bound'])!r}",
                  f"    v_disturbance_bound: {float(bounds['v_disturbance_bound'])!r}"]
    if bounds:
        # the others under their own key: the node has no parameters for them (yet)
        lines += ["# The real robot's bounds (docs/realism.md), the run's own times "
                  f"{_margin()}; v_noise_bound_equivalent can be told to today's filter as v_noise_bound.",
                  "identified_bounds:"]
        lines += [f"  {name}: {float(value)!r}" for name, value in bounds.items()]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


def _margin() -> float:
    from safefilter.tools.identify.bounds import MARGIN

    return MARGIN


def plot_identification(run: Run, ident: Identification, path) -> Path:
    """Measured ``v_{k+1}`` vs the one-step prediction ``a v_k + b u_k``, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, u, y, t = run.triples()
    pred = ident.predict(x, u)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.0, 5.6), sharex=True, layout="constrained")
    t1 = t + run.dt
    ax1.plot(t1, y, ".", ms=3, label=r"measured $v_{k+1}$")
    ax1.plot(t1, pred, "-", lw=1.0, label=rf"predicted $a v_k + b u_k$ ($\tau$ = {ident.tau:.4g} s, k = {ident.k:.4g})")
    ax1.step(t, u, where="post", lw=0.8, color="0.5", label=r"command $u_k$")
    ax1.set_ylabel("speed [m/s]")
    ax1.set_title(f"One-step prediction, {ident.n} ticks of {run.dt:g} s")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(t1, y - pred, ".", ms=3, label="residual")
    if ident.noise_bound is not None:
        slab = (1.0 + ident.a) * ident.noise_bound
        for s in (slab, -slab):
            ax2.axhline(s, color="r", lw=0.8, ls=":")
        ax2.plot([], [], color="r", lw=0.8, ls=":", label=rf"$\pm(1 + a)W$, W = {ident.noise_bound:g} m/s")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("residual [m/s]")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)
    path = Path(path)
    try:
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path


def _fmt_ci(ci) -> str:
    return f"[{ci[0]:.6g}, {ci[1]:.6g}]"


def report(run: Run, ident: Identification) -> str:
    lines = [f"input: {run.source}"]
    if run.notes:
        lines.append("  " + "; ".join(run.notes))
    lines += [
        f"{ident.n} triples (v_k, u_k, v_k+1) at dt = {ident.dt:g} s",
        f"least squares: a = {ident.a:.6g} {_fmt_ci(ident.a_ci)}, b = {ident.b:.6g} {_fmt_ci(ident.b_ci)}, "
        f"residual std {ident.residual_std:.3g} m/s, largest |residual| {ident.max_abs_residual:.3g} m/s",
        f"  tau = {ident.tau:.6g} s, 95% interval {_fmt_ci(ident.tau_ci)}",
        f"  k   = {ident.k:.6g}, 95% interval {_fmt_ci(ident.k_ci)}",
    ]
    if ident.box is not None:
        tl, th, kl, kh = ident.box
        lines.append(f"set membership (noise bound {ident.noise_bound:g} m/s, prior tau in "
                     f"[{ident.prior[0]:g}, {ident.prior[1]:g}], k in [{ident.prior[2]:g}, {ident.prior[3]:g}]): "
                     f"tau in [{tl:.6g}, {th:.6g}] s, k in [{kl:.6g}, {kh:.6g}]")
        at_prior = [name for name, val, p in zip(("tau_lo", "tau_hi", "k_lo", "k_hi"), ident.box, ident.prior)
                    if math.isclose(val, p, rel_tol=1e-9)]
        if at_prior:
            lines.append(f"  {', '.join(at_prior)} only bounded by the prior (the data do not limit them)")
        if ident.skipped:
            lines.append(f"  {ident.skipped} sample(s) not used by the polygon (vertex capacity): the box is larger")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``safefilter identify PATH [--ego-topic T --cmd-topic T --dt DT --noise-bound W] --out DIR``."""
    ap = argparse.ArgumentParser(
        prog="safefilter identify",
        description="Identify the ego plant (tau, k) from a rosbag2 bag or a limo-sim .npz log.")
    ap.add_argument("path", help="rosbag2 bag directory (MCAP or sqlite3) or limo-sim .npz log")
    ap.add_argument("--out", required=True, help="output directory (created): identified.yaml, identification.png")
    ap.add_argument("--ego-topic", help="ego odometry topic (nav_msgs/msg/Odometry); default: from the bag")
    ap.add_argument("--cmd-topic", help="command topic (geometry_msgs/msg/Twist); default: from the bag")
    ap.add_argument("--dt", type=float, help="tick [s]; default: the median command interval")
    ap.add_argument("--noise-bound", type=float, help="bound W [m/s] on the odometry speed's error: set-membership box")
    ap.add_argument("--prior", type=float, nargs=4, metavar=("TAU_LO", "TAU_HI", "K_LO", "K_HI"),
                    default=DEFAULT_PRIOR, help="prior box of the set-membership estimate (default: %(default)s)")
    ap.add_argument("--start", type=float,
                    help="use ticks from this time on [s from the start of the bag; scenario time of a .npz]")
    ap.add_argument("--end", type=float, help="use ticks up to this time [s, as --start]")
    ap.add_argument("--time", choices=("auto", "stamp", "receipt"), default="auto",
                    help="odometry time base for bags (default: auto)")
    ap.add_argument("--bounds", action="store_true",
                    help="also the real robot's bounds: command delay, disturbance bound (with --noise-bound), "
                         "odometry latency and jitter from the stamps (docs/realism.md)")
    args = ap.parse_args(argv)
    try:
        run = load_run(args.path, ego_topic=args.ego_topic, cmd_topic=args.cmd_topic, dt=args.dt,
                       time_base=args.time)
        run = run.window(args.start, args.end)
        bounds = None
        noise_bound = args.noise_bound
        if args.bounds:
            # the set of the first-order model is then the one for the noise and the disturbance
            bounds = real_robot_bounds(run, args.noise_bound, tuple(args.prior))
            noise_bound = bounds.get("v_noise_bound_equivalent", noise_bound)
        ident = identify(run, noise_bound=noise_bound, prior=tuple(args.prior))
    except IdentificationError as exc:
        print(f"safefilter identify: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"safefilter identify: reading a bag needs rosbags (pip install -e '.[ros]'): {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # rosbags reader errors (not a bag, corrupt)
        print(f"safefilter identify: cannot read {args.path!r}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(report(run, ident))
    if bounds:
        print("real robot's bounds: " + ", ".join(f"{name} = {value:.4g}" for name, value in bounds.items()))
    yaml_path = write_params_yaml(ident, out / "identified.yaml", source=run.source, bounds=bounds)
    png = plot_identification(run, ident, out / "identification.png")
    print(f"wrote {yaml_path}, {png}")
    return 0
