"""Plots return figures and draw what they say."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pistonslap.signal import envelope_features, fast_kurtogram  # noqa: E402
from pistonslap.signal.plots import (plot_impulse_phase_demo, plot_kurtogram, plot_phase_polar,  # noqa: E402
                                     plot_squared_envelopes, save_figure)
from pistonslap.signal.synthetic import synthetic_recording  # noqa: E402


def test_all_plots(tmp_path):
    rec = synthetic_recording(2000.0, 1.0, pressure=True, seed=1)
    r = fast_kurtogram(rec["accel"].data, rec["accel"].fs, 5)
    fig = plot_kurtogram(r)
    assert fig.axes[0].images[0].get_array().shape == r.grid.shape
    save_figure(fig, tmp_path / "k.png")
    assert (tmp_path / "k.png").stat().st_size > 1000

    fa = envelope_features(rec)
    fb = envelope_features(synthetic_recording(2000.0, 1.0, pressure=True, bursts=((200.0, 5.0),), seed=2))
    fig2, ax = plt.subplots()
    assert plot_squared_envelopes([fa, fb], ["a", "b"], ax=ax) is fig2
    assert len(ax.lines) == 2 and ax.lines[0].get_xdata().max() > 1400  # two cycles

    P = np.vstack([fa.phase_cycles, fb.phase_cycles])
    lab = np.r_[np.ones(fa.n_cycles), 3 * np.ones(fb.n_cycles)].astype(int)
    fig3 = plot_phase_polar(P, labels=lab, harmonics=range(1, 11))
    assert len([a for a in fig3.axes if a.name == "polar"]) == 10

    fig4 = plot_impulse_phase_demo()
    polar = [a for a in fig4.axes if a.name == "polar"]
    assert len(polar) == 5
    # harmonic 1: signals 1, 2, 3 lag by 90 deg each; harmonic 2 by 180
    for h, step in ((0, -90.0), (1, -180.0)):
        ang = np.array([np.rad2deg(line.get_xdata()[1]) for line in polar[h].lines])
        assert np.allclose((np.diff(ang) - step + 180) % 360 - 180, 0, atol=1e-9)
    for f in (fig, fig2, fig3, fig4):
        plt.close(f)
