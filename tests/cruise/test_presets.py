"""Presets: one word per recommended setup, the same in Python, the node's parameters and the CLI;
explicit values override a preset; adaptive mode is never configured without exact rows by accident."""

import warnings
from pathlib import Path

import pytest
import yaml

from safefilter import PAPER, CruiseParams, preset
from safefilter.cli import main, node_argv, study_params, _parser
from safefilter.cruise.filter import CruiseFilter
from safefilter.cruise.presets import PRESETS, UnsafeModeWarning, check_mode
from safefilter.names import MODES
from safefilter.ros.config import NodeConfig
from safefilter.tools.study import StudyConfig, run_plant

ROOT = Path(__file__).resolve().parents[2]
#: The settings measured best on the random family (issue 18; docs/presets.md).
BEST_PLAN = dict(nominal="predictive", graded_blocks=1, block=16, horizon_rows="rate", horizon_margin=0.0,
                 horizon_caution=1.0, alpha1=30.0, sampling="exact")


def test_paper_is_the_papers_law_and_numbers():
    params, mode = preset("paper")
    assert mode == "paper" and params == PAPER.params == CruiseParams()


def test_learned_is_adaptive_with_exact_rows_and_the_best_plan():
    params, mode = preset("learned")
    assert mode == "adaptive"
    assert {name: getattr(params, name) for name in BEST_PLAN} == BEST_PLAN
    assert params.invariant == "lag"
    cruise, mode = preset("learned_cruise")
    assert mode == "adaptive" and cruise == params.replace(invariant="braking")


def test_robust_is_a_box_holding_the_papers_model_and_plant():
    params, mode = preset("robust")
    assert mode == "robust" and params.sampling == "exact"
    assert params.tau_lo <= min(PAPER.tau_hat, params.tau) and params.tau_hi >= max(PAPER.tau_hat, params.tau)
    assert params.k_lo <= min(PAPER.k_hat, params.k) and params.k_hi >= max(PAPER.k_hat, params.k)


def test_explicit_values_override_a_preset():
    params, mode = preset("learned", alpha1=5.0, v_noise_bound=0.002, mode="robust")
    assert (mode, params.alpha1, params.v_noise_bound) == ("robust", 5.0, 0.002)
    assert params.replace(alpha1=30.0, v_noise_bound=0.0) == preset("learned").params
    with pytest.raises(ValueError, match="preset"):
        preset("fast")
    with pytest.raises(ValueError, match="alpah1"):
        preset("learned", alpah1=5.0)
    with pytest.raises(ValueError, match="horizon"):
        preset("learned", horizon=40)  # the fields' own checks still apply


def test_a_preset_runs_as_a_filter():
    f = CruiseFilter(*preset("learned_cruise", u_min=0.0))
    f.reset(0.5)
    assert f.mode == "adaptive" and f.step(0.0, 0.0, 0.5, 3.0, 0.2, 0.0).u >= 0.0


# -- adaptive without exact rows: never by accident


@pytest.mark.parametrize("name", list(PRESETS))
def test_no_preset_reaches_adaptive_without_exact_rows(name):
    for mode in MODES:
        params, got = preset(name, mode=mode)
        assert got == mode and (mode != "adaptive" or params.sampling == "exact")
        with pytest.raises(ValueError, match="sampling"):
            preset(name, mode="adaptive", sampling="continuous")


def test_check_mode_refuses_adaptive_without_exact_rows():
    with pytest.raises(ValueError, match="sampling"):
        check_mode(CruiseParams(), "adaptive")
    for mode in MODES:
        check_mode(CruiseParams(sampling="exact"), mode)
        if mode != "adaptive":
            check_mode(CruiseParams(), mode)


def test_the_node_gives_adaptive_exact_rows_and_refuses_continuous():
    assert NodeConfig.from_values({"mode": "adaptive"}).params.sampling == "exact"
    assert NodeConfig.from_values({"mode": "hocbf"}).params.sampling == "continuous"
    with pytest.raises(ValueError, match="sampling"):
        NodeConfig.from_values({"mode": "adaptive", "sampling": "continuous"})
    with pytest.raises(ValueError, match="sampling"):
        NodeConfig.from_values({"preset": "learned", "sampling": "continuous"})
    # at run time: switching a hocbf node (continuous rows) to adaptive alone is refused
    with pytest.raises(ValueError, match="sampling"):
        NodeConfig().with_changes({"mode": "adaptive"})
    both = NodeConfig().with_changes({"mode": "adaptive", "sampling": "exact"})
    assert (both.mode, both.params.sampling) == ("adaptive", "exact")
    with pytest.raises(ValueError, match="sampling"):
        NodeConfig(mode="adaptive")


def test_a_filter_built_directly_warns_for_adaptive_without_exact_rows():
    with pytest.warns(UnsafeModeWarning, match="sampling='exact'"):
        CruiseFilter(CruiseParams(), mode="adaptive")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        CruiseFilter(CruiseParams(sampling="exact"), mode="adaptive")
        CruiseFilter(CruiseParams(), mode="hocbf")


#: Plants of the default study (seed 0) on which adaptive/open_loop with continuous rows
#: crossed the line (c > 0 at a sample); found with the rows forced continuous.
UNSAFE_PLANTS = (2, 7, 19)


def test_the_studys_adaptive_runs_with_exact_rows_and_keeps_the_gap():
    config = StudyConfig(plants=max(UNSAFE_PLANTS) + 1, modes=("adaptive",), nominals=("open_loop",))
    rows = [row for i in UNSAFE_PLANTS for row in run_plant(config, i)]
    assert len(rows) == len(UNSAFE_PLANTS) and all(r["max_c"] <= 0.0 for r in rows), rows
    assert config.params.sampling == "continuous"
    assert config.controller_params(mode="adaptive").sampling == "exact"
    assert config.controller_params(mode="hocbf").sampling == "continuous"


def test_the_cli_builds_params_from_a_preset_with_flags_overriding(tmp_path):
    args = _parser().parse_args(["study", "--out", str(tmp_path), "--preset", "learned", "--block", "8"])
    params, modes, nominals = study_params(args)
    assert (modes, nominals) == (("adaptive",), ("predictive",))
    assert params == preset("learned", block=8).params
    args = _parser().parse_args(["study", "--out", str(tmp_path)])
    assert study_params(args) == (CruiseParams(), None, None)
    assert main(["study", "--plants", "1", "--out", str(tmp_path), "--preset", "learned",
                 "--sampling", "continuous"]) == 2


def test_node_preset_flag_becomes_the_node_parameter():
    assert node_argv(["--preset", "learned"]) == ["--ros-args", "-p", "preset:=learned"]
    assert node_argv(["--preset=robust", "--ros-args", "-p", "alpha1:=5.0"]) == [
        "--ros-args", "-p", "alpha1:=5.0", "--ros-args", "-p", "preset:=robust"]
    assert node_argv(["--ros-args", "-p", "mode:=robust"]) == ["--ros-args", "-p", "mode:=robust"]
    with pytest.raises(ValueError, match="preset"):
        node_argv(["--preset", "fast"])
    assert main(["node", "--preset", "fast"]) == 2


def test_node_parameters_from_a_preset_with_explicit_values_overriding():
    cfg = NodeConfig.from_values({"preset": "learned", "alpha1": 5.0, "v_noise_bound": 0.002})
    expected = preset("learned", alpha1=5.0, v_noise_bound=0.002)
    assert (cfg.params, cfg.mode) == tuple(expected)
    assert NodeConfig.from_values({"preset": "robust", "mode": "hocbf"}).mode == "hocbf"
    with pytest.raises(ValueError, match="preset"):
        NodeConfig.from_values({"preset": "fast"})
    with pytest.raises(ValueError, match="start-up"):
        cfg.with_changes({"preset": "paper"})
    # a run-time change keeps the preset's values it does not touch
    assert cfg.with_changes({"alpha1": 6.0}).params == expected.params.replace(alpha1=6.0)


# the cruise node's parameter files (config/obstacle_filter.yaml is the obstacle filter's)
CRUISE_CONFIGS = sorted(path for path in (ROOT / "config").glob("*.yaml")
                        if "safety_filter" in yaml.safe_load(path.read_text()))


def test_the_cruise_configs_were_found():
    assert {path.name for path in CRUISE_CONFIGS} >= {"limo.yaml", "limo_adaptive.yaml", "multi_limo.yaml"}


@pytest.mark.parametrize("path", CRUISE_CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_use_a_preset(path):
    values = yaml.safe_load(path.read_text())["safety_filter"]["ros__parameters"]
    assert values.get("preset") in PRESETS, path.name
    cfg = NodeConfig.from_values(values)
    check_mode(cfg.params, cfg.mode)


def test_limo_yaml_lists_the_paper_presets_values():
    values = yaml.safe_load((ROOT / "config" / "limo.yaml").read_text())["safety_filter"]["ros__parameters"]
    listed, bare = NodeConfig.from_values(values), NodeConfig.from_values({"preset": values["preset"]})
    assert (listed.params, listed.mode) == (bare.params, bare.mode)
