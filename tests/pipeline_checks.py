"""Checks shared by the main-job tests (the fast synthetic one and the slow simulated one)."""
import json
import shutil

import h5py
import pytest

from pistonslap.cli import main


def check_diagnosis_never_reads_truth(work, results, tmp_path, capsys, n_files):
    """`pistonslap diagnose` gives the same JSON with /truth deleted, and the job's own p_slap."""
    files = sorted((work / "rig_cases" / "cases").glob("*.h5"))
    blind = []
    for f in files:
        g = tmp_path / f.name
        shutil.copy(f, g)
        with h5py.File(g, "a") as h:
            del h["truth"]
        blind.append(str(g))
    assert main(["diagnose", "--model", str(work / "model"), *map(str, files)]) == 0
    a = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert main(["diagnose", "--model", str(work / "model"), *blind]) == 0
    b = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(a) == len(b) == len(files) == n_files
    for x, y in zip(a, b):
        x.pop("recording"), y.pop("recording")
        assert x == y
    by_id = {c["case_id"]: c for c in results["cases"]}
    for f, x in zip(files, a):   # the job's diagnosis = the CLI's on the saved model
        assert x["p_slap"] == pytest.approx(by_id[f.stem]["p_slap"], rel=1e-9, abs=1e-12)
        assert x["slap"] == by_id[f.stem]["slap"]
    return a
