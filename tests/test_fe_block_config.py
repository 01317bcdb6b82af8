"""Block YAML: loads, validates, names the bad field."""
import pytest

from pistonslap.config import ConfigError, from_mapping
from pistonslap.fe_block.config import BlockConfig, load_block_config


@pytest.mark.parametrize("name", ["3sfe", "3sfe_coarse"])
def test_shipped_blocks_load(name):
    cfg = load_block_config(name)
    assert cfg.name == name
    assert cfg.reduction.cutoff_hz >= 8000.0
    assert [a.name for a in cfg.accelerometers][0] == "accel"


@pytest.mark.parametrize("mapping, field", [
    ({"geometry": {"side_wall_thickness": -0.001}}, "block.geometry.side_wall_thickness"),
    ({"mesh": {"order": 3}}, "block.mesh.order"),
    ({"damping": {"model": "viscous"}}, "block.damping.model"),
    ({"material": {"poissons_ratio": 0.5}}, "block.material.poissons_ratio"),
    ({"reduction": {"cutof_hz": 8000}}, "block.reduction.cutof_hz"),
    ({"accelerometers": [{"name": "a", "position": [0, 0, 0]}, {"name": "a", "position": [0, 0, 1]}]},
     "block.accelerometers"),
])
def test_bad_values_name_the_field(mapping, field):
    with pytest.raises(ConfigError) as e:
        from_mapping(BlockConfig, mapping, "block")
    assert e.value.field == field


def test_cli_block_build_registered():
    from pistonslap.cli import build_parser

    args = build_parser().parse_args(["block-build", "3sfe_coarse"])
    assert args.func.__module__ == "pistonslap.fe_block.cli"
