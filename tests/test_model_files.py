"""Model files that extend another (``extends``): the merged file is the base with the named
keys laid over it, and every error names the file chain and the key."""

import numpy as np
import pytest

import sailctrl
from sailctrl.errors import ModelFileError
from sailctrl.models import load_config, merge_tables


def test_merge_tables_merges_tables_and_replaces_values():
    base = {"a": {"x": 1, "y": [1, 2], "t": {"p": 1, "q": 2}}, "b": 3, "n": [{"i": 1}]}
    child = {"a": {"y": [5], "t": {"q": 7}}, "n": [{"i": 2}, {"i": 3}], "c": 4}
    out = merge_tables(base, child)
    assert out == {"a": {"x": 1, "y": [5], "t": {"p": 1, "q": 7}}, "b": 3,
                   "n": [{"i": 2}, {"i": 3}], "c": 4}
    assert base["a"]["t"] == {"p": 1, "q": 2}            # the inputs are not changed


def test_ikaros_srp_is_ikaros_with_its_keys_overridden():
    srp, _ = load_config("ikaros_srp")
    same, _ = load_config("ikaros", **{"srp.enabled": True, "srp.rcd_width": 1.5,
                                       "srp.sun_direction": [0.3, 0.0, 0.954],
                                       "reduction.membrane": "linear"})
    assert {k for k in srp if srp[k] != same[k]} == {"name", "description"}
    assert srp["name"] == "ikaros_srp" and srp["mesh"] == same["mesh"]
    plant = sailctrl.load_model("ikaros_srp", **{"mesh.n": 2})
    assert plant.input_labels == ["tx", "ty", "tz", "refl1", "refl2", "refl3", "refl4"]


def test_a_file_extending_another_builds_the_overridden_plant(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "heavy.toml").write_text('extends = "rods5"\n[rods]\nmass = 2.0\n')
    (tmp_path / "heavier.toml").write_text('extends = "sub/heavy.toml"\n[rods]\nlength = 1.5\n')
    a = sailctrl.load_model(tmp_path / "heavier.toml")
    b = sailctrl.load_model("rods5", **{"rods.mass": 2.0, "rods.length": 1.5})
    c = sailctrl.load_model("rods5")
    x = np.random.default_rng(0).standard_normal(a.nstates) * 0.1
    u = np.array([0.3])
    np.testing.assert_array_equal(a.dynamics(0.0, x, u), b.dynamics(0.0, x, u))
    assert not np.allclose(a.dynamics(0.0, x, u), c.dynamics(0.0, x, u))


def test_extends_errors_name_the_file_and_the_key(tmp_path):
    def write(name, text):
        (tmp_path / name).write_text(text)
        return tmp_path / name

    f = write("typo.toml", 'extends = "rods5"\n[rods]\nmas = 2.0\n')
    with pytest.raises(ModelFileError, match=r"typo\.toml \(extends .*rods5\.toml\).*'rods\.mas'"):
        load_config(f)
    f = write("missing.toml", 'extends = "no_such_model"\n')
    with pytest.raises(ModelFileError, match=r"missing\.toml: extends: .*no_such_model"):
        load_config(f)
    f = write("nofile.toml", 'extends = "gone/base.toml"\n')
    with pytest.raises(ModelFileError, match=r"nofile\.toml: extends: model file .*gone/base\.toml"
                                             r".* does not exist"):
        load_config(f)
    f = write("number.toml", "extends = 3\n")
    with pytest.raises(ModelFileError, match=r"number\.toml: extends: must be .* got 3"):
        load_config(f)
    write("a.toml", 'extends = "b.toml"\n')
    write("b.toml", 'extends = "a.toml"\n')
    with pytest.raises(ModelFileError, match=r"cycle \(a\.toml -> b\.toml -> a\.toml\)"):
        load_config(tmp_path / "a.toml")
    # a typo in the base file is named too, with the chain that reached it
    write("base.toml", (sailctrl.models.model_path("rods5").read_text()
                        .replace("[rods]", "[rods]\nlenght = 1.0", 1)))
    f = write("child.toml", 'extends = "base.toml"\n')
    with pytest.raises(ModelFileError, match=r"child\.toml \(extends .*base\.toml\).*lenght"):
        load_config(f)


def test_run_keys_ignore_keys_added_later_at_their_default():
    """The run cache's plant key (``plant_digest``) is the validated configuration without the
    keys added after runs were cached, where they sit at their default (``LATER_KEYS``): the same
    plant keeps its cached runs, another plant gets other keys."""
    from sailctrl.reduction.hub_pipeline import LATER_KEYS, plant_digest
    coarse = {"mesh.n": 2}
    base = sailctrl.load_model("ikaros", **coarse)
    assert {("simulation", "max_step"), ("tethers", "center_pretension")} <= set(LATER_KEYS)
    for (table, key), default in LATER_KEYS.items():
        assert base.config[table][key] == default
    same = sailctrl.load_model("ikaros", **coarse, **{"tethers.center_pretension": 0.0})
    assert plant_digest(same) == plant_digest(base)
    other = [sailctrl.load_model("ikaros", **coarse, **{"tethers.center_pretension": 0.3}),
             sailctrl.load_model("ikaros", **coarse, **{"simulation.max_step": 0.25}),
             sailctrl.load_model("ikaros", **coarse, **{"tethers.center_damping": 4.0})]
    keys = {plant_digest(p) for p in other} | {plant_digest(base)}
    assert len(keys) == 4
