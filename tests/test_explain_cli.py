"""The explain command's argument and input errors: one line, exit code 2, no files written."""
from __future__ import annotations

from pistonslap.cli import main


def test_missing_recording_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["explain", "--engine", "toyota_3sfe", str(tmp_path / "nope.h5"), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.h5" in err[0] and "no such file" in err[0]
    assert not (out / "report.json").exists()


def test_bad_cycles_names_the_option(tmp_path, capsys):
    rc = main(["explain", "--engine", "toyota_3sfe", "x.h5", "--out", str(tmp_path), "--cycles", "0"])
    assert rc == 2
    assert "--cycles" in capsys.readouterr().err


def test_unknown_candidate_is_rejected(tmp_path, capsys):
    from pistonslap.recording import Channel, Recording
    import numpy as np
    p = tmp_path / "r.h5"
    Recording(2000.0, 80.0, "toyota_3sfe", "measurement",
              {"accel": Channel(np.zeros(100), 25600.0, "m/s^2", "acceleration"),
               "tacho": Channel(np.zeros(100), 25600.0, "V", "tacho")}).write(p)
    rc = main(["explain", "--engine", "toyota_3sfe", str(p), "--out", str(tmp_path / "o"),
               "--library", "pin_offset,warp_drive"])
    assert rc == 2
    assert "warp_drive" in capsys.readouterr().err


def test_stated_speed_far_from_the_tacho_is_refused(tmp_path, capsys):
    # the model would be simulated at the file's 3000 rpm while the tacho says 2000
    from pistonslap.signal.synthetic import synthetic_recording
    rec = synthetic_recording(2000.0, 1.0, pressure=True)
    rec.speed_rpm = 3000.0
    p = rec.write(tmp_path / "wrong_speed.h5")
    out = tmp_path / "out"
    rc = main(["explain", "--engine", "toyota_3sfe", str(p), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "speed_rpm = 3000" in err[0] and "tacho reads 2000" in err[0]
    assert not (out / "report.json").exists()


def test_one_recorded_cycle_is_refused(tmp_path, capsys):
    # one cycle has no cycle-to-cycle scatter, which is the yardstick
    from pistonslap.signal.synthetic import synthetic_recording
    p = synthetic_recording(2000.0, 0.12, pressure=True).write(tmp_path / "short.h5")
    rc = main(["explain", "--engine", "toyota_3sfe", str(p), "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 complete engine cycle" in err[0] and ">= 2" in err[0]


def test_model_block_defaults_to_the_main_jobs():
    # the speed figures are measured on it; the block defaults' block is ~5x slower per run
    import argparse

    from pistonslap.explain.cli import register
    from pistonslap.fe_block.config import load_block_config
    from pistonslap.pipeline import RunConfig
    sub = argparse.ArgumentParser().add_subparsers()
    register(sub)
    args = sub.choices["explain"].parse_args(["--engine", "toyota_3sfe", "--out", "o", "x.h5"])
    assert args.block == RunConfig().block == "3sfe_sweep"
    assert load_block_config(args.block).name == "3sfe_sweep"
