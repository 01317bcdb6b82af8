"""The pressure commands, run through their own argparse registration."""
import argparse

import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.engine_model import Engine, default_engine
from pistonslap.engine_model import pressure_cli
from pistonslap.engine_model.pressure import pressures


def run(argv):
    parser = argparse.ArgumentParser(prog="pistonslap")
    pressure_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_pressure_table_and_csv(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert run(["pressure", "--speed", "2000", "--load", "80", "--misfire", "2",
                "--set", "combustion.ignition_offset_deg=3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2000   80.0" in text and "wrote" in text
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    e = default_engine().with_overrides({"combustion.ignition_offset_deg": 3.0})
    tr = pressures(e, 2000, 80, misfire=(2,))
    assert data.shape == (7200, 5)
    assert np.allclose(data[:, 1:], tr.p[0].T, rtol=1e-5)
    with pytest.raises(ConfigError, match="--out"):
        run(["pressure", "--out", str(out)])          # nine points, one CSV: refused
    with pytest.raises(ConfigError, match="combustion.wiebe_m"):
        run(["pressure", "--set", "combustion.wiebe_m=-1"])


def test_pressure_fit_writes_an_engine(tmp_path, capsys):
    true = default_engine().with_overrides({"combustion.ignition_deg_btdc": 24.0})
    tr = pressures(true, 2000, 80)
    csv = tmp_path / "meas.csv"
    th = tr.crank_deg[::4]
    csv.write_text("crank_deg,pressure_Pa\n" + "".join(f"{a},{b}\n" for a, b in zip(th, tr.p[0, 0, ::4])))
    out = tmp_path / "fitted.yaml"
    assert run(["pressure-fit", "--trace", str(csv), "--speed", "2000", "--load", "80",
                "--params", "ignition_deg_btdc", "--out", str(out)]) == 0
    assert "converged" in capsys.readouterr().out
    fitted = Engine.load(out)
    assert fitted.combustion.ignition_deg_btdc == pytest.approx(24.0, abs=0.05)
    bad = tmp_path / "bad.csv"
    bad.write_text("crank_deg,pressure_Pa\n" + "".join(f"{i},{'nan' if i == 7 else 1e5}\n" for i in range(40)))
    with pytest.raises(ConfigError, match="p_measured_Pa"):
        run(["pressure-fit", "--trace", str(bad), "--speed", "2000", "--load", "80"])
