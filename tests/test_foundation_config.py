"""Validation at the boundary: engine YAML into typed dataclasses."""
import subprocess
import sys

import pytest

from pistonslap.config import ConfigError, load_yaml, replace_path
from pistonslap.engine_model import Engine, default_engine, engine_file


def test_default_engine_is_the_seed_engine():
    e = default_engine()
    assert e.bore == pytest.approx(0.086) and e.stroke == pytest.approx(0.086)
    assert tuple(e.firing_order) == (1, 3, 4, 2)
    assert e.clearance.normal == pytest.approx(5e-5)
    # firing order 1-3-4-2: cylinder firing TDCs 0, 540, 180, 360 deg
    assert [e.firing_tdc_deg(c) for c in (1, 2, 3, 4)] == [0.0, 540.0, 180.0, 360.0]
    assert e.crank_throw_deg(4) == 0.0 and e.crank_throw_deg(2) == 180.0


@pytest.mark.parametrize("override, field, allowed", [
    ({"clearance.normal": -1e-5}, "clearance.normal", "> 0"),
    ({"conrod.length": 0.03}, "conrod", ""),
    ({"firing_order": [1, 2, 2, 4]}, "firing_order", "permutation"),
    ({"clearance.factors": [1, 2]}, "clearance.factors", "4 factors"),
    ({"contact.stiffnes": 1e10}, "contact.stiffnes", "stiffness"),
    ({"bore": "wide"}, "bore", "number"),
    ({"combustion.cov_peak_pressure": 2.0}, "combustion.cov_peak_pressure", "<= 0.5"),
])
def test_unphysical_values_are_refused_with_field_value_and_allowed(override, field, allowed):
    with pytest.raises(ConfigError) as info:
        default_engine().with_overrides(override)
    err = info.value
    assert err.field.startswith(field)
    assert allowed in err.allowed
    assert repr(err.value)[:2] in str(err)


def test_rod_shorter_than_crank_radius(tmp_path):
    text = engine_file().read_text().replace("length: 0.143", "length: 0.042").replace(
        "cg_from_big_end: 0.048", "cg_from_big_end: 0.014")
    p = tmp_path / "e.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        Engine.load(p)
    assert "conrod.length" in str(info.value) and "crank radius" in str(info.value)


def test_unknown_and_missing_fields(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text(engine_file().read_text() + "\nturbo: true\n")
    with pytest.raises(ConfigError, match="turbo"):
        Engine.load(p)
    p.write_text(engine_file().read_text().replace("bore: 0.086", ""))
    with pytest.raises(ConfigError, match="engine.bore.*required"):
        Engine.load(p)


def test_bad_yaml_and_missing_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("a: [1, 2\nb: 3\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_yaml(p)
    with pytest.raises(ConfigError, match="existing YAML file"):
        load_yaml(tmp_path / "nope.yaml")


def test_exponent_floats_and_overrides_round_trip(tmp_path):
    e = default_engine()
    assert e.film.stiffness == 2.0e5           # written "2.0e5" in YAML
    e2 = replace_path(e, "contact.stiffness", "2e10")
    assert e2.contact.stiffness == 2e10 and e.contact.stiffness != 2e10
    e3 = e.with_clearance_factors([6, 1, 1, 1])
    assert e3.radial_clearance(1) == pytest.approx(3e-4)
    path = e3.save(tmp_path / "e3.yaml", header="test")
    assert Engine.load(path) == e3


def test_thermal_clearance_change():
    e = default_engine().with_overrides({"thermal.piston_temp_rise_K": 20.0})
    # Al piston grows more than the iron liner: clearance shrinks by alpha dT D/2
    assert e.radial_clearance(2) == pytest.approx(5e-5 - 2.1e-5 * 20 * 0.043)
    cold = default_engine().with_overrides({"thermal.piston_temp_rise_K": -60.0,
                                            "thermal.liner_temp_rise_K": -40.0})
    assert cold.radial_clearance(1) > 5e-5  # a cold engine runs with a larger gap


def test_cli_help_lists_commands_and_exits_zero():
    out = subprocess.run([sys.executable, "-m", "pistonslap.cli", "--help"],
                         capture_output=True, text=True)
    assert out.returncode == 0
    assert "COMMAND" in out.stdout
