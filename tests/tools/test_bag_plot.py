"""``safefilter plot`` and the bag reader on real rosbag2 files with non-default topic names.

The bag is written with ``rosbags`` (MCAP and sqlite3) in the layout the node
records: ego and front odometry, the commands and the node's diagnostics
(one per tick, values as the node writes them), on topics named as on some
other robot, plus decoys of the same types. The data come from
``simulate()``, so the test knows what every figure must show.
"""

import numpy as np
import pytest

from safefilter import PAPER
from safefilter.ros.bag import read_bag, select_topics
from safefilter.tools.plot import plot_bag, plot_main
from safefilter.tools.simulation import simulate
from tests.bagfiles import diagnostics, odometry, twist, write_bag

EGO, FRONT, CMD, DIAG = "/robot1/odom", "/robot2/odom", "/robot1/cmd", "/robot1/safety_filter/diagnostics"


def _node_bag(path, storage="mcap", n_unarmed=5):
    """A recording of the paper scenario in hocbf mode; ``n_unarmed`` ticks before arming (fallback 0)."""
    ref = simulate(PAPER, mode="hocbf", controller=(PAPER.params.tau, PAPER.params.k))
    tick_ns = int(PAPER.params.dt * 1e9)
    t0 = 50 * 10**9
    msgs = []
    n = len(ref.u)
    for j in range(-n_unarmed, n):
        i = max(j, 0)
        ts = t0 + (j + n_unarmed) * tick_ns
        armed = j >= 0
        u = float(ref.u[i]) if armed else 0.0
        msgs += [
            (EGO, "odom", ts, odometry(ts, ref.p[i], ref.v[i])),
            (FRONT, "odom", ts, odometry(ts, ref.p_f[i], ref.v_f[i])),
            (CMD, "cmd", ts, twist(u)),
            ("/robot2/cmd_vel", "cmd", ts, twist(0.1)),  # decoy: the front robot's commands
            ("/diagnostics", "diag", ts, diagnostics(ts, {"temperature": 40.0}, name="motor")),  # decoy
            (DIAG, "diag", ts, diagnostics(ts, {
                "p": float(ref.p[i]), "v": float(ref.v[i]), "p_f": float(ref.p_f[i]), "v_f": float(ref.v_f[i]),
                "ego_stamp": ts * 1e-9, "front_stamp": ts * 1e-9, "u": u, "armed": armed,
                "s": float(ref.t[i]) if armed else float("nan"),
                **({"u_nom": float(ref.u_nom[i]), "c": float(ref.c[i])} if armed else {}),
            }, message="ok" if armed else "waiting for arm")),
        ]
    write_bag(path, msgs, storage=storage)
    return ref


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_topics_are_taken_from_the_bag_by_type_and_the_diagnostics_content(tmp_path, storage):
    _node_bag(tmp_path / "bag", storage)
    topics = select_topics(tmp_path / "bag")
    assert {role: t.name for role, t in topics.items()} == {"ego": EGO, "front": FRONT, "cmd": CMD, "diagnostics": DIAG}
    assert "safety_filter status" in topics["diagnostics"].reason
    assert "reported p " in topics["ego"].reason and "reported p_f" in topics["front"].reason
    run = read_bag(tmp_path / "bag")
    assert run["armed"].sum() == 150 and len(run["ego_p"]) == 155 and run["topics"]["cmd"].name == CMD


def test_plot_with_other_topic_names_draws_the_bags_data_and_says_which_topics(tmp_path, monkeypatch, capsys):
    """Defect 4 (plot read only the default names: 'no armed tick'), and the swapped-p/p_f mutant:
    the curves drawn are compared with the data written into the bag."""
    ref = _node_bag(tmp_path / "bag")
    import safefilter.tools.figures as figures

    drawn = {}
    real_save = figures._save

    def spy(fig, path):  # record every line of the real figure, then save it as usual
        drawn[str(path).rsplit("/", 1)[-1]] = {line.get_label(): (np.asarray(line.get_xdata(), float),
                                                                   np.asarray(line.get_ydata(), float))
                                               for ax in fig.axes for line in ax.get_lines()}
        return real_save(fig, path)

    monkeypatch.setattr(figures, "_save", spy)
    assert plot_main([str(tmp_path / "bag"), "--out", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr().out
    assert f"diagnostics: {DIAG} (holds the safety_filter status)" in printed
    assert f"ego: {EGO}" in printed and f"front: {FRONT}" in printed and f"cmd: {CMD}" in printed
    n = len(ref.u)
    t = ref.t[:n]
    positions = drawn["positions.png"]
    x, y = positions["p (ego)"]
    np.testing.assert_array_equal(x, t)
    np.testing.assert_array_equal(y, ref.p[:n])
    x, y = positions[r"$p_\mathrm{front}$"]
    np.testing.assert_array_equal(x, t)
    np.testing.assert_array_equal(y, ref.p_f[:n])
    inputs = drawn["control_inputs.png"]
    x, y = inputs["u (published)"]
    np.testing.assert_array_equal(y[:n], ref.u)
    x, y = inputs["u_nom"]
    np.testing.assert_array_equal(y[:n], ref.u_nom)


def test_plot_diagnostics_topic_option_and_errors(tmp_path, capsys):
    _node_bag(tmp_path / "bag")
    result = plot_bag(tmp_path / "bag", tmp_path / "fig", diagnostics_topic=DIAG)
    assert result.topics["diagnostics"].reason == "given" and all(p.exists() for p in result.paths)
    assert plot_main([str(tmp_path / "bag"), "--diagnostics-topic", "/diagnostics", "--out", str(tmp_path)]) == 2
    assert "no armed tick on /diagnostics" in capsys.readouterr().err
    assert plot_main([str(tmp_path / "bag"), "--diagnostics-topic", "/nope", "--out", str(tmp_path)]) == 2
    assert "'/nope' (--diagnostics-topic) is not in the bag" in capsys.readouterr().err
    # a bag without the node's diagnostics
    write_bag(tmp_path / "plain", [(EGO, "odom", 10**9, odometry(10**9, 0.0, 0.0)),
                                   ("/diagnostics", "diag", 10**9, diagnostics(10**9, {}, name="motor"))])
    assert plot_main([str(tmp_path / "plain"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no diagnostics topic holds a safety_filter status" in err and "/diagnostics" in err
