"""The figures read saved runs and show what matters: the disturbance marked, errors on
a symmetric-log axis, torques scaled without the outlier, no empty figure."""

from __future__ import annotations

import numpy as np
import pytest

from fjr_drake.output import plotting


def _run(path, controller="proposed", case="nominal", peak=50.0, n=2, t_end=4.0):
    """A hand-made run log of `n` joints: a pulse on [2.3, 2.31) s and a torque peak."""
    t = np.arange(0.0, t_end + 5e-4, 1e-3)
    q_d = np.vstack([np.sin(t + j) for j in range(n)])
    x = np.zeros((4 * n, t.size))
    x[0:n] = q_d + 1e-3 * np.exp(-t)
    disturbance = np.zeros((n, t.size))
    disturbance[:, (t >= 2.3) & (t < 2.31)] = 100.0
    tau = np.zeros((n, t.size))
    tau[:, t.size // 2] = peak
    file = path / f"{controller}_{case}.npz"
    np.savez(file, t=t, x=x, q_desired=q_d, tau=tau, disturbance=disturbance)
    return file


def test_disturbance_windows_are_where_it_is_non_zero():
    t = np.arange(10) * 0.1
    w = np.zeros((2, 10))
    w[0, 2:4] = 1.0
    w[1, 7] = -3.0
    assert plotting.disturbance_windows(t, w) == [
        (0.2, 0.30000000000000004),
        (0.7000000000000001, 0.7000000000000001),
    ]
    assert plotting.disturbance_windows(t, np.zeros((2, 10))) == []


def test_an_outlier_is_off_scale_and_the_rest_keep_their_scale():
    limit, off = plotting.off_scale({"paper_robust": 520.0, "proposed": 76.0, "improved": 92.0})
    assert off == ["paper_robust"] and limit == pytest.approx(1.1 * 92.0)
    limit, off = plotting.off_scale({"a": 100.0, "b": 60.0})  # within the ratio: all kept
    assert off == [] and limit == pytest.approx(110.0)


def test_paper_figures_write_only_what_their_runs_can_fill(tmp_path, monkeypatch):
    """One nominal run: Figs. 1-2 and the grids (one row), no empty Figs. 3-4 (and no
    matplotlib warning, which the suite makes an error). The torque panel keeps the
    paper's law on scale and says that the outlier is off it; the error axis is
    symmetric-log; the disturbance is marked."""
    runs = tmp_path / "runs"
    runs.mkdir()
    _run(runs, "proposed", peak=50.0)
    _run(runs, "paper_robust", peak=600.0)
    figures = {}
    save = plotting._save

    def keep(fig, path, dpi):
        figures[path.name] = fig
        texts = [t.get_text() for ax in fig.axes for t in ax.texts]
        figures[path.name + ":texts"] = texts
        return save(fig, path, dpi)

    monkeypatch.setattr(plotting, "_save", keep)
    written = plotting.paper_figures(runs, tmp_path)
    assert sorted(p.name for p in written) == [
        "fig1_angles.png",
        "fig2_velocities.png",
        "torques.png",
        "tracking_errors.png",
    ]
    torques = figures["torques.png"].axes[0]
    assert torques.get_ylim()[1] == pytest.approx(1.1 * 50.0)
    assert any("paper_robust off scale (peak 600 N m)" in t for t in figures["torques.png:texts"])
    assert figures["tracking_errors.png"].axes[0].get_yscale() == "symlog"
    # the pulse: a band from 2.3 s, and a zoom column that starts just before it
    fig1 = figures["fig1_angles.png"]
    zoom = fig1.axes[1].get_xlim()
    assert zoom[0] == pytest.approx(2.3 - plotting.ZOOM_BEFORE)
    assert any(p.get_x() == pytest.approx(2.3) for p in fig1.axes[0].patches)


def test_run_figure_loops_over_the_joints(tmp_path):
    """Three joints: three curves per panel; seven: the norm over the joints."""
    for n, curves in ((3, 3), (7, 1)):
        npz = _run(tmp_path, f"proposed{n}", n=n)
        assert plotting.n_joints(plotting.load_run(npz)) == n
        signals = plotting._joint_signals(plotting.load_run(npz), "error")
        assert len(signals) == curves
        path = plotting.run_figure(npz, tmp_path / f"run{n}.png")
        assert path.stat().st_size > 20_000
