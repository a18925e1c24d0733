"""Design file: the paper's default, round trip, and every class of bad input."""

from __future__ import annotations

import tomllib

import pytest

from designer.design import (
    DesignError,
    default_design,
    design_from_dict,
    design_to_toml,
    load_design,
)


def test_default_is_the_paper(design):
    v, c, o = design.vehicle, design.controller, design.observer
    assert v.mass == 1.636 and v.arm_length == 0.225
    assert v.inertia == (0.0232, 0.0249, 0.0342)
    assert c.k1 == (40.0, 30.0, 30.0) and c.k2 == (23.0, 16.5, 16.5)
    assert (c.alpha1, c.alpha2, c.nu, c.mu) == (0.5385, 0.70, 0.001, 0.1)
    assert o.rho == (2.0, 4.5, 2.0) and o.L == 1.2


def test_toml_round_trip(design_file):
    loaded = load_design(design_file())
    assert loaded == default_design()
    assert loaded.digest() == default_design().digest()


def test_digest_changes_with_content(design_file):
    assert load_design(design_file(("L = 1.2", "L = 1.3"))).digest() != default_design().digest()


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("[observer]", "[observr]", "unknown section [observr]"),
        ("L = 1.2", "L = 1.2\nLd = 3.0", "unknown key observer.Ld = 3.0"),
        ("L = 1.2", 'L = "big"', 'observer.L = "big": must be a number'),
        ("L = 1.2", "L = true", "observer.L = true: must be a number"),  # TOML, not Python
        ("mass = 1.636", "mass = 1979-05-27", "vehicle.mass = 1979-05-27: must be a number"),
        ("L = 1.2", "L = nan", "observer.L = nan: must be finite"),
        ("nu = 0.001", "nu = inf", "controller.nu = inf: must be finite"),
        (
            "k1 = [40.0, 30.0, 30.0]",
            "k1 = [40.0, 30.0]",
            "controller.k1 = [40.0, 30.0]: must be an array of 3",
        ),
        (
            "k1 = [40.0, 30.0, 30.0]",
            'k1 = [40.0, "x", 30.0]',
            'controller.k1[1] = "x": must be a number',
        ),
        ("L = 1.2", "", "missing key observer.L"),
        (
            'reaching_update = "implicit"',
            'reaching_update = "magic"',
            'controller.reaching_update = "magic": must be one of',
        ),
        (
            'c_prefix = "ctsm"',
            'c_prefix = "x; system(1)"',
            'module.c_prefix = "x; system(1)": must be a lower-case C identifier',
        ),
        ('name = "ctsm_att_control"', 'name = "../etc"', 'module.name = "../etc"'),
        ('param_prefix = "CTSM"', 'param_prefix = "TOOLONG"', "module.param_prefix"),
        ("rate_hz = 400.0", "rate_hz = 0.0", "loop.rate_hz = 0.0: must be > 0"),
        ("rate_hz = 400.0", "rate_hz = 10.0", "loop.rate_hz = 10.0: its period"),
    ],
)
def test_bad_input_names_file_key_value_rule(design_file, old, new, expected):
    path = design_file((old, new))
    with pytest.raises(DesignError) as exc:
        load_design(path)
    msg = str(exc.value)
    assert msg.startswith(str(path) + ":"), msg
    assert expected in msg, msg


def test_missing_section():
    with pytest.raises(DesignError, match=r"missing section \[vehicle\]"):
        design_from_dict({}, source="x.toml")


def test_not_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[vehicle\nmass = 1")
    with pytest.raises(DesignError, match="not valid TOML"):
        load_design(p)


def test_unreadable(tmp_path):
    with pytest.raises(DesignError, match="cannot read design file"):
        load_design(tmp_path / "absent.toml")


def test_a_refused_string_is_shown_as_typed() -> None:
    """Messages quote a string value as the file has it: é, not \\u00e9."""
    doc = tomllib.loads(design_to_toml(default_design()))
    doc["module"]["name"] = "ctsm_é"
    with pytest.raises(DesignError, match='module.name = "ctsm_é": must be a lower-case'):
        design_from_dict(doc, "u.toml")
