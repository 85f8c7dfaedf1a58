"""One declaration per parameter: validation, ROS descriptors, the README table and the shipped YAML
files all come from it; a run-time change keeps every parameter it does not touch."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from safefilter import names
from safefilter.cruise import tick as ck
from safefilter.cruise.filter import CruiseFilter
from safefilter.ros.config import NodeConfig, node_parameter_specs
from safefilter.cruise.params import PAPER, CruiseParams
from safefilter.cruise.presets import mode_defaults
from safefilter.parameters import CHECKS, parameter_specs

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import parameter_table  # noqa: E402


def test_every_parameter_is_declared_with_unit_check_and_description():
    specs = node_parameter_specs()
    assert list(specs)[: len(CruiseParams.field_names())] == list(CruiseParams.field_names())
    for name, spec in specs.items():
        assert spec["check"] in CHECKS, name
        assert len(spec["description"]) > 10, name
        if spec["check"] == "choice":
            assert spec["default"] in spec["choices"], name


def test_validation_comes_from_the_declaration():
    # each check kind refuses what it should, naming the field
    for name, bad in (("tau", 0.0), ("q", -1.0), ("v_ref", math.inf), ("nominal", "closed"), ("tau_lo", -0.5)):
        with pytest.raises(ValueError, match=name):
            CruiseParams(**{name: bad})
    for name, bad in (("cmd_vel_topic", ""), ("record_path", 3), ("diagnostics_period", -1.0), ("executor", "x")):
        with pytest.raises(ValueError, match=name):
            NodeConfig(**{name: bad})
    assert CruiseParams(dt=1).dt == 1.0 and isinstance(CruiseParams(dt=1).dt, float)


def test_shared_names_have_one_home():
    import safefilter.cruise
    import safefilter.ros.logic
    import safefilter.tools.simulation

    for module in (safefilter.cruise, safefilter.tools.simulation, safefilter.ros.logic):
        assert not hasattr(module, "MODES") or module.MODES is names.MODES
    assert set(ck.MODES) == set(names.MODES)
    assert parameter_specs(NodeConfig)["mode"]["choices"] == names.MODES
    assert set(names.STATUS_NAMES) == {names.OPTIMAL, names.RELAXED, names.INVALID_INPUT, names.INACCURATE}


def test_parameter_tables_in_docs_are_generated_from_the_declarations():
    tables = parameter_table.tables()
    for key, page in parameter_table.PAGES.items():
        text = page.read_text()
        assert parameter_table.page_with_table(text, tables[key]) == text, (
            f"{page.name}'s parameter table is out of date: run python scripts/parameter_table.py --write")
    # every declared parameter is in exactly one of the tables
    rows = [line.split("`")[1] for table in tables.values() for line in table.splitlines() if line.startswith("| `")]
    assert sorted(rows) == sorted(node_parameter_specs())


@pytest.mark.parametrize("path", sorted((ROOT / "config").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_yaml_files_use_declared_parameters_with_valid_values(path):
    doc = yaml.safe_load(path.read_text())
    (node_name, section), = doc.items()
    values = section["ros__parameters"]
    if node_name == "obstacle_filter":  # the obstacle filter's node (tests/ros/test_obstacle_logic.py)
        from safefilter.ros.obstacle_logic import Configuration
        from safefilter.ros.obstacle_logic import node_parameter_specs as obstacle_specs

        assert not set(values) - set(obstacle_specs()), f"{path.name}: unknown parameters"
        Configuration.from_values(values)
        return
    unknown = set(values) - set(node_parameter_specs())
    assert not unknown, f"{path.name}: unknown parameters {sorted(unknown)}"
    NodeConfig.from_values(values)  # ValueError naming the field if a value is bad


def test_limo_yaml_lists_every_parameter():
    values = yaml.safe_load((ROOT / "config" / "limo.yaml").read_text())["safety_filter"]["ros__parameters"]
    assert set(values) == set(node_parameter_specs())


def test_a_change_keeps_an_explicit_robust_box():
    """Defect: with_changes dropped tau_lo..k_hi, so changing alpha1 turned robust into hocbf."""
    box = {"mode": "robust", "tau_lo": 0.1, "tau_hi": 0.3, "k_lo": 1.2, "k_hi": 1.4}
    cfg = NodeConfig.from_values(box)
    new = cfg.with_changes({"alpha1": 0.5})
    assert (new.params.tau_lo, new.params.tau_hi, new.params.k_lo, new.params.k_hi) == (0.1, 0.3, 1.2, 1.4)
    assert new.params.alpha1 == 0.5
    # the behaviour: the same command as a filter built with the box and the new gain
    ref = CruiseFilter(CruiseParams(tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4, alpha1=0.5), mode="robust")
    got = CruiseFilter(new.params, mode="robust")
    state = (1.0, 0.0, 0.5, 2.2, 0.1, 0.0)
    ref.reset(0.5), got.reset(0.5)
    assert got.step(*state).u == ref.step(*state).u
    # a box left at "the model value" follows the model when the model changes
    follow = NodeConfig.from_values({"tau_lo": -1.0}).with_changes({"tau": 0.2})
    assert follow.params.tau_lo == 0.2


def test_cruise_mem_layout_config_apart_from_state():
    names_in_order = [row[0] for row in (*ck.CONFIG_LAYOUT, *ck.STATE_LAYOUT)]
    assert len(set(names_in_order)) == len(names_in_order)
    offset = 0
    for name, slots, _ in (*ck.CONFIG_LAYOUT, *ck.STATE_LAYOUT):
        assert getattr(ck, name) == ck.OFFSETS[name] == offset
        offset += slots
    assert offset == ck.MEM_SIZE and ck.CONFIG_SIZE == ck.OFFSETS[ck.STATE_LAYOUT[0][0]]
    # arming and ticking change the state slots only, never the configuration
    for mode in names.MODES:
        f = CruiseFilter(PAPER.params.replace(tau_lo=0.1, k_hi=1.4, **mode_defaults(mode)), mode=mode)
        before = f._mem[: ck.CONFIG_SIZE].copy()
        f.reset(0.5)
        for i in range(30):
            f.step(0.1 * i, 0.02 * i, 0.5, 1.6, 0.1, 0.0)
        np.testing.assert_array_equal(f._mem[: ck.CONFIG_SIZE], before)
        assert f._mem[ck.ARMED] == 1.0
