"""A finished simulation leaves nothing behind (real Exudyn)."""
from __future__ import annotations

import gc
import weakref

from pistonslap.engine_model import load_engine, simulate
from pistonslap.engine_model.model import CrankTrainModel


def test_the_model_and_its_exudyn_system_are_freed_after_simulate(monkeypatch):
    # the system holds user functions bound to the model and the model holds the system: a
    # cycle through C++ the garbage collector cannot see; simulate must break it (close)
    made = []
    init = CrankTrainModel.__init__

    def recording_init(self, *a, **k):
        init(self, *a, **k)
        made.append(weakref.ref(self))
    monkeypatch.setattr(CrankTrainModel, "__init__", recording_init)
    rec = simulate(load_engine("toyota_3sfe"), 3000.0, 80.0, cycles=1, warmup_cycles=1,
                   outputs="minimal")
    assert rec.channels
    gc.collect()
    assert len(made) == 1 and made[0]() is None


def test_close_is_idempotent():
    from pistonslap.engine_model.pressure import pressures
    eng = load_engine("toyota_3sfe")
    m = CrankTrainModel(eng, 3000.0, 80.0, pressures(eng, 3000.0, 80.0, n_cycles=1), step_s=1 / 25600)
    m.close()
    m.close()
    assert m.mbs is None and m.SC is None
