"""Controller files name their bounds anywhere in the file (docs: api.md, 'Command line').

``torque_max``, ``target_axis`` and ``tip_deflection_max`` are read from ``[bounds]`` (their
documented home), the top level or any other table; one key given in two places with
different values is an error naming both places.  Cheap: files are loaded and validated
(``load_controller``), no closed loop is run.
"""

import copy
import re
import tomllib
from pathlib import Path

import pytest

from sailctrl.control.controller_file import BOUND_KEYS, _gather_bounds, load_controller
from sailctrl.errors import ModelFileError

CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"
RATE = CONTROLLERS / "nutation_rate.toml"
MPC = CONTROLLERS / "attitude_mpc_rigid_craft.toml"
TORQUE_LINE = re.compile(r"^torque_max = 0\.2 .*\n", re.M)


def _variant(tmp_path, text, name="variant.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _without_bound(text, key):
    """``text`` with the line of ``key`` under [bounds] removed, and that line."""
    m = re.search(rf"^{key} = .*\n", text, re.M)
    assert m, key
    return text[:m.start()] + text[m.end():], m.group(0).split("#")[0].strip() + "\n"


def _at_top(text, line):
    """``text`` with ``line`` inserted before its first table."""
    i = text.index("\n[") + 1
    return text[:i] + line + text[i:]


def _in_table(text, table, line):
    """``text`` with ``line`` inserted as the first key of ``[table]``."""
    head = f"[{table}]\n"
    i = text.index(head) + len(head)
    return text[:i] + line + text[i:]


@pytest.mark.parametrize("f", sorted(CONTROLLERS.glob("*.toml")), ids=lambda f: f.stem)
def test_shipped_files_load_with_their_bounds(f):
    cfg = load_controller(f)
    given = tomllib.loads(f.read_text())["bounds"]
    assert set(given) <= set(BOUND_KEYS)
    for key in BOUND_KEYS:
        want = given.get(key)
        assert cfg["bounds"][key] == (float(want) if isinstance(want, int) else want), key


def test_torque_max_at_top_level(tmp_path):
    text, line = _without_bound(RATE.read_text(), "torque_max")
    cfg = load_controller(_variant(tmp_path, _at_top(text, line)))
    assert cfg["bounds"] == load_controller(RATE)["bounds"]
    assert "torque_max" not in cfg


@pytest.mark.parametrize("table", ["rate", "run", "plant", "metrics"])
def test_torque_max_in_another_table(tmp_path, table):
    text, line = _without_bound(RATE.read_text(), "torque_max")
    cfg = load_controller(_variant(tmp_path, _in_table(text, table, line)))
    assert cfg["bounds"] == load_controller(RATE)["bounds"]
    assert "torque_max" not in cfg[table]
    assert cfg[table] == load_controller(RATE)[table]


def test_pointing_bounds_spread_over_the_file(tmp_path):
    """All three bound keys out of [bounds] (top level, [mpc], [run]): the same config."""
    text = MPC.read_text()
    text, torque = _without_bound(text, "torque_max")
    text, axis = _without_bound(text, "target_axis")
    text, tip = _without_bound(text, "tip_deflection_max")
    text = _in_table(_in_table(_at_top(text, torque), "mpc", axis), "run", tip)
    cfg, ref = load_controller(_variant(tmp_path, text)), load_controller(MPC)
    assert {k: v for k, v in cfg.items() if k != "_source"} == {
        k: v for k, v in ref.items() if k != "_source"}


def test_the_same_value_in_two_places_is_fine(tmp_path):
    text = _in_table(_at_top(RATE.read_text(), "torque_max = 0.2\n"), "rate", "torque_max = 0.2\n")
    assert load_controller(_variant(tmp_path, text))["bounds"] == load_controller(RATE)["bounds"]


def test_an_int_and_its_float_are_the_same_value(tmp_path):
    text = TORQUE_LINE.sub("torque_max = 1\n", RATE.read_text())
    text = _at_top(text, "torque_max = 1.0\n")
    assert load_controller(_variant(tmp_path, text))["bounds"]["torque_max"] == 1.0


def test_two_values_in_two_places_name_both(tmp_path):
    f = _variant(tmp_path, _at_top(RATE.read_text(), "torque_max = 0.3\n"))
    with pytest.raises(ModelFileError) as exc:
        load_controller(f)
    msg = str(exc.value)
    assert str(f) in msg and "torque_max" in msg
    assert "bounds.torque_max = 0.2" in msg and re.search(r"(?<![.\w])torque_max = 0\.3", msg)


def test_two_values_in_two_other_tables_name_both(tmp_path):
    text, _ = _without_bound(RATE.read_text(), "torque_max")
    text = _in_table(_in_table(text, "rate", "torque_max = 0.2\n"), "run", "torque_max = 0.25\n")
    with pytest.raises(ModelFileError, match=r"torque_max: .*run\.torque_max = 0\.25.*"
                                             r"rate\.torque_max = 0\.2\b"):
        load_controller(_variant(tmp_path, text))


def test_conflicting_target_axis_names_both(tmp_path):
    f = _variant(tmp_path, _in_table(MPC.read_text(), "mpc", "target_axis = [0.0, 0.0, 1.0]\n"))
    with pytest.raises(ModelFileError, match=r"target_axis: .*bounds\.target_axis = \[0\.17.*"
                                             r"mpc\.target_axis = \[0\.0, 0\.0, 1\.0\]"):
        load_controller(f)


def test_missing_everywhere_is_still_a_missing_required_key(tmp_path):
    text, _ = _without_bound(RATE.read_text(), "torque_max")
    with pytest.raises(ModelFileError, match=r"bounds\.torque_max: missing required key"):
        load_controller(_variant(tmp_path, text))
    text, _ = _without_bound(MPC.read_text(), "target_axis")
    with pytest.raises(ModelFileError, match=r"bounds\.target_axis: missing required key for "
                                             r"kind 'attitude_mpc'"):
        load_controller(_variant(tmp_path, text))


@pytest.mark.parametrize("where", ["bounds", "top"])
def test_a_misspelled_bound_is_still_unknown(tmp_path, where):
    text, _ = _without_bound(RATE.read_text(), "torque_max")
    text = (_in_table(text, "bounds", "torqe_max = 0.2\n") if where == "bounds"
            else _at_top(text, "torqe_max = 0.2\n"))
    name = "bounds.torqe_max" if where == "bounds" else "torqe_max"
    with pytest.raises(ModelFileError, match=rf"unknown key '{re.escape(name)}'"):
        load_controller(_variant(tmp_path, text))


def test_a_misspelled_key_beside_a_good_bound_is_unknown(tmp_path):
    text = _in_table(_at_top(RATE.read_text(), "torque_max = 0.2\n"), "rate", "torqe_max = 0.2\n")
    with pytest.raises(ModelFileError, match=r"unknown key 'rate\.torqe_max'"):
        load_controller(_variant(tmp_path, text))


def test_a_bad_bound_is_named_where_it_stands(tmp_path):
    text, _ = _without_bound(RATE.read_text(), "torque_max")
    with pytest.raises(ModelFileError, match=r"rate\.torque_max: must be > 0, got -1\.0"):
        load_controller(_variant(tmp_path, _in_table(text, "rate", "torque_max = -1.0\n")))
    with pytest.raises(ModelFileError, match=r": torque_max: expected float, got str"):
        load_controller(_variant(tmp_path, _at_top(text, 'torque_max = "big"\n')))


def test_an_override_replaces_the_bound_wherever_it_stands(tmp_path):
    text, line = _without_bound(RATE.read_text(), "torque_max")
    f = _variant(tmp_path, _at_top(text, line))
    for key in ("bounds.torque_max", "torque_max", "rate.torque_max"):
        assert load_controller(f, **{key: 0.5})["bounds"]["torque_max"] == 0.5, key
    assert load_controller(RATE, torque_max=0.5)["bounds"]["torque_max"] == 0.5
    with pytest.raises(ModelFileError, match=r"torque_max \(override\) = 0\.5.*"
                                             r"bounds\.torque_max \(override\) = 0\.4"):
        load_controller(f, **{"torque_max": 0.5, "bounds.torque_max": 0.4})
    with pytest.raises(ModelFileError, match=r"bounds\.torque_max: must be > 0, got -1\.0"):
        load_controller(f, **{"bounds.torque_max": -1.0})


def test_gathering_changes_nothing_it_is_given(tmp_path):
    data = tomllib.loads(_in_table(RATE.read_text(), "rate", "torque_max = 0.2\n"))
    data["target_axis"] = [0.0, 0.0, 1.0]
    before = copy.deepcopy(data)
    out = _gather_bounds(data, "f")
    assert data == before
    assert out["bounds"] == {"torque_max": 0.2, "target_axis": [0.0, 0.0, 1.0]}
    data["rate"]["torque_max"] = 0.3
    before = copy.deepcopy(data)
    with pytest.raises(ModelFileError):
        _gather_bounds(data, "f")
    assert data == before
