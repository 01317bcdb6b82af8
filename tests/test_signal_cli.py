"""pistonslap features / kurtogram commands."""
import json

import pytest

from pistonslap.cli import main
from pistonslap.signal.synthetic import synthetic_recording


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("sig")
    a = synthetic_recording(2000.0, 1.0, pressure=True, seed=1).write(d / "a.h5")
    b = synthetic_recording(1500.0, 1.0, bursts=((200.0, 5.0),), cam=True, seed=2).write(d / "b.h5")
    return d, a, b


def test_features_prints_and_saves(files, capsys):
    d, a, b = files
    out = d / "f.json"
    assert main(["features", str(a), str(b), "--band", "500", "3000", "--json", str(out), "--show", "3"]) == 0
    text = capsys.readouterr().out
    assert "firing TDC by pressure" in text and "firing TDC by cam" in text
    assert "harmonic" in text and "phase_deg" in text
    data = json.loads(out.read_text())
    fa = data[str(a)]
    assert fa["band_hz"] == [500.0, 3000.0] and len(fa["amplitude"]) == 40 and len(fa["phase_deg"]) == 40
    # burst of b at 200 deg: harmonic 1 phase -100 deg
    assert abs(data[str(b)]["phase_deg"][0] + 100.0) < 1.0


def test_kurtogram_prints_pick_and_saves_figure(files, capsys):
    d, a, _ = files
    fig = d / "k.png"
    assert main(["kurtogram", str(a), "--nlevel", "5", "--out", str(fig)]) == 0
    text = capsys.readouterr().out
    assert "Kmax" in text and "level" in text and "fc" in text
    assert fig.is_file() and fig.stat().st_size > 1000


def test_kurtogram_default_depth_follows_a_short_recording(files, tmp_path, capsys):
    _, a, _ = files
    # 25.6 kHz x 1 s allows 7 levels: no note
    assert main(["kurtogram", str(a)]) == 0
    assert "note" not in capsys.readouterr().err
    short = synthetic_recording(2000.0, 0.2, pressure=True, seed=1).write(tmp_path / "short.h5")
    assert main(["kurtogram", str(short)]) == 0            # 5120 samples: 5 levels
    cap = capsys.readouterr()
    assert "Kmax" in cap.out and "allow 5 level(s), not 7" in cap.err
    assert main(["kurtogram", str(short), "--nlevel", "7"]) == 2   # asked for: refused, as before
    assert "at most 5" in capsys.readouterr().err


@pytest.mark.parametrize("argv,msg", [
    (["features", "{d}/missing.h5"], "no such file"),
    (["features", "{a}", "--band", "3000", "400"], "band_hz"),
    (["features", "{a}", "--channel", "nope"], "no channel 'nope'"),
    (["kurtogram", "{a}", "--nlevel", "30"], "nlevel"),
    (["features", "{d}/bad.h5"], "not an HDF5 file"),
])
def test_bad_input_exits_2_with_one_line(files, capsys, argv, msg):
    d, a, _ = files
    (d / "bad.h5").write_text("not hdf5")
    argv = [s.format(d=d, a=a) for s in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err and err.count("\n") == 1
    assert not (d / "missing.json").exists()
