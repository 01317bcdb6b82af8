"""Case store: torn index lines, files without index lines, queries."""
import numpy as np
import pytest

from pistonslap.cases.store import CaseStore, StoreError, parse_where
from pistonslap.cases.study import expand_study, study_from_mapping
from pistonslap.recording import Channel, Recording


def _cases():
    s = study_from_mapping({"name": "t", "operating_points": {"speeds_rpm": [1500, 2000], "loads_Nm": [80]},
                            "fault_states": [{"name": "healthy"},
                                             {"name": "slap", "clearance_factors": [3, 1, 1, 1]}]})
    return expand_study(s)


def _rec(c):
    x = np.sin(np.arange(100) * 0.1) * c.speed_rpm
    return Recording(c.speed_rpm, c.load_Nm, "toyota_3sfe", "simulation",
                     {"accel": Channel(x, 25600.0, "m/s^2", "acceleration")}, truth={"seed": 0})


def test_done_failed_and_query(tmp_path):
    cases = _cases()
    st = CaseStore(tmp_path / "s")
    st.record_done(cases[0], _rec(cases[0]), 1.5)
    st.record_failed(cases[1], "SolverError: diverged")
    st.record_done(cases[2], _rec(cases[2]), 2.0)
    assert st.is_done(cases[0].case_id) and not st.is_done(cases[1].case_id)
    assert {e["case_id"] for e in st.query(status="done")} == {cases[0].case_id, cases[2].case_id}
    assert [e["reason"] for e in st.query(status="failed")] == ["SolverError: diverged"]
    hits = st.query(parse_where(["speed_rpm=1500"]))
    assert {e["params"]["speed_rpm"] for e in hits} == {1500.0} and len(hits) == 2
    assert len(st.query({"slap_cylinders": 1})) == 1     # list-valued parameter: contains
    assert len(st.query({"fault_state": "healthy", "speed_rpm": "1500"})) == 1
    assert st.get(cases[0].case_id[:6])["case_id"] == cases[0].case_id
    with pytest.raises(StoreError):
        st.get("zzzz")
    with pytest.raises(StoreError):
        parse_where(["speed_rpm"])
    # a later success replaces an earlier failure
    st.record_done(cases[1], _rec(cases[1]), 1.0)
    assert st.is_done(cases[1].case_id)


def test_torn_index_line_is_ignored_and_not_glued_to_the_next(tmp_path):
    cases = _cases()
    st = CaseStore(tmp_path / "s")
    st.record_done(cases[0], _rec(cases[0]), 1.0)
    with open(st.index_path, "ab") as fh:     # a writer killed mid-line
        fh.write(b'{"case_id": "abc", "sta')
    assert len(st.events()) == 1 and st.skipped_lines == 1
    st.record_done(cases[1], _rec(cases[1]), 1.0)
    ev = st.events()
    assert [e["case_id"] for e in ev] == [cases[0].case_id, cases[1].case_id]
    assert st.skipped_lines == 1


def test_reconcile_indexes_orphan_files_and_drops_corrupt_ones(tmp_path):
    cases = _cases()
    st = CaseStore(tmp_path / "s")
    _rec(cases[0]).write(st.path_of(cases[0].case_id))      # killed before the index line
    st.path_of(cases[1].case_id).write_bytes(b"not hdf5")    # cannot happen with os.replace, but
    (st.root / "cases" / "x.h5.123.tmp").write_bytes(b"partial")
    assert st.reconcile(cases) == 1
    assert st.is_done(cases[0].case_id)
    assert not st.path_of(cases[1].case_id).exists()
    assert not list((st.root / "cases").glob("*.tmp"))
    assert st.reconcile(cases) == 0


def test_store_path_must_be_a_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StoreError):
        CaseStore(f)


def test_progress_shows_rate_and_eta():
    import io
    from pistonslap.cases.progress import Progress

    class TTY(io.StringIO):
        def isatty(self):
            return True
    s = TTY()
    p = Progress(4, "t", stream=s)
    p.update()
    p.update(ok=False)
    line = p.line()
    assert "2/4" in line and "1 failed" in line and "cases/h" in line and "ETA" in line
    assert "\r" in s.getvalue()
    p.close()
