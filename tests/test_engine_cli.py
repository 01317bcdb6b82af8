"""``pistonslap simulate``: bad input exits 2 naming the field, and writes no file."""
import subprocess
import sys

import pytest

from pistonslap.cli import main
from pistonslap.recording import Recording, read_truth

BASE = ["simulate", "--speed", "2000", "--load", "80", "--cycles", "1"]


@pytest.mark.parametrize("extra,field", [
    (["--set", "contact.stiffness=-1"], "contact.stiffness"),
    (["--set", "contact.stiffnes=2e10"], "contact.stiffnes"),
    (["--set", "film.damping=abc"], "film.damping"),
    (["--set", "stroke=0.4"], "conrod.length"),
    (["--set", "noequals"], "--set"),
    (["--clearance", "9:3"], "--clearance"),
    (["--clearance", "1:-3"], "factors"),
    (["--clearance", "one:3"], "--clearance"),
    (["--misfire", "7"], "--misfire"),
    (["--engine", "/no/such/engine.yaml"], "engine"),
    (["--block", "no_such_block"], "--block"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, field):
    out = tmp_path / "case.h5"
    rc = main(BASE + ["--out", str(out)] + extra)
    err = capsys.readouterr().err
    assert rc == 2
    assert field in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_speed_exits_2(tmp_path, capsys):
    out = tmp_path / "case.h5"
    rc = main(["simulate", "--speed", "-5", "--load", "80", "--cycles", "1", "--out", str(out)])
    assert rc == 2 and "--speed" in capsys.readouterr().err and not out.exists()


def test_simulate_writes_a_recording(tmp_path):
    out = tmp_path / "case.h5"
    proc = subprocess.run([sys.executable, "-m", "pistonslap.cli", "simulate", "--speed", "3000", "--load", "50",
                           "--clearance", "2:3", "--set", "contact.restitution=0.4", "--cycles", "1",
                           "--warmup", "0", "--outputs", "compact", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rec = Recording.read(out)
    assert rec.speed_rpm == 3000 and rec.load_Nm == 50
    assert rec["side_thrust_1"].fs == 25600.0          # compact: forces low-passed to fs
    truth = read_truth(out)
    assert truth["clearance_m"]["2"] == pytest.approx(1.5e-4)
    assert truth["engine"]["contact"]["restitution"] == 0.4


def test_simulate_without_a_block_says_there_is_no_accelerometer(tmp_path, capsys):
    out = tmp_path / "rigid.h5"
    assert main(BASE + ["--warmup", "0", "--outputs", "minimal", "--out", str(out)]) == 0
    assert "accel" not in Recording.read(out).channels
    assert "no accelerometer" in capsys.readouterr().err


def test_simulate_with_a_block_writes_its_accelerometer(tmp_path, capsys):
    import yaml

    from pistonslap.fe_block.config import BlockConfig, BlockMesh, Reduction, block_config_mapping
    # a coarse block (first-order mesh, 4 kHz reduction): quick to build and to simulate
    cfg = BlockConfig(name="cli_test", mesh=BlockMesh(maxh=0.05, maxh_bore=0.025, maxh_sensor=0.02, order=1),
                      reduction=Reduction(cutoff_hz=4000.0, max_modes=40))
    path = tmp_path / "block.yaml"
    path.write_text(yaml.safe_dump(block_config_mapping(cfg), sort_keys=False))
    out = tmp_path / "flex.h5"
    assert main(BASE + ["--warmup", "0", "--outputs", "minimal", "--block", str(path), "--out", str(out)]) == 0
    rec = Recording.read(out)
    assert rec["accel"].unit == "m/s^2" and rec["accel"].data.std() > 0
    assert "no accelerometer" not in capsys.readouterr().err
