"""What the figures show: the run's report (Fig. 1, Fig. 2) and the sweep's histograms.

Each figure is drawn from a synthetic run whose errors are known by construction
(a follower placed at a fixed offset in its leader's frame has constant rho and
phi), and the test reads the figure back: legend entries, snapshot labels, axis
limits against the plotted lines, tick labels' boxes.
"""
import math

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from formation_fmu.analysis import report  # noqa: E402
from formation_fmu.analysis.metrics import PHI_TOLERANCE, RHO_TOLERANCE, Pair  # noqa: E402


def _run(stop_time, followers, curved=True, dt=0.01):
    """Rows of a synthetic run: a leader on a circle (or a line) and *followers*, each
    ``(name, leader, rho, phi, rho_d, phi_d, decay)``: placed at distance rho(t) and angle
    phi(t) from its leader, rho(t) = rho_d + (rho - rho_d) e^(-t/decay) (decay None: the
    offset holds, the error never settles)."""
    t = np.arange(0.0, stop_time + dt / 2, dt)
    names = ["leader"] + [f[0] for f in followers]
    data = np.zeros(len(t), dtype=[("time", float)] + [(f"{n}.{v}", float) for n in names
                                                       for v in ("x", "y", "theta")])
    data["time"] = t
    if curved:
        w = 2 * math.pi / 40.0
        data["leader.x"], data["leader.y"] = 10 * np.sin(w * t), 10 * (1 - np.cos(w * t))
        data["leader.theta"] = w * t
    else:
        data["leader.x"] = t
    pairs = []
    for name, leader, rho, phi, rho_d, phi_d, decay in followers:
        fade = np.ones_like(t) if decay is None else np.exp(-t / decay)
        r = rho_d + (rho - rho_d) * fade
        p = phi_d + (phi - phi_d) * fade
        th = data[f"{leader}.theta"]
        data[f"{name}.x"] = data[f"{leader}.x"] - r * np.cos(th + p)
        data[f"{name}.y"] = data[f"{leader}.y"] - r * np.sin(th + p)
        data[f"{name}.theta"] = th
        pairs.append(Pair(name, f"controller_{name}", leader, rho_d, phi_d))
    return data, pairs


def _legend(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_trajectory_legend_names_each_robot_once_in_a_chain():
    data, pairs = _run(20.0, [("follower1", "leader", 1.5, 0.0, 1.5, 0.0, 1.0),
                              ("follower2", "follower1", 1.5, 0.0, 1.5, 0.0, 1.0),
                              ("follower3", "follower2", 1.5, 0.0, 1.5, 0.0, 1.0)], curved=False)
    fig = report.trajectories_figure(data, pairs)
    try:
        labels = _legend(fig.axes[0])
        assert labels.count("leader") == 1
        for f in ("follower1", "follower2", "follower3"):
            assert sum(label.startswith(f + " ") for label in labels) == 1, labels
        # follower1 and follower2 lead too, but are drawn once, in their own colour
        black = [ln for ln in fig.axes[0].lines if ln.get_color() == "black" and len(ln.get_xdata()) > 1]
        assert len(black) == 1
    finally:
        plt.close(fig)


@pytest.mark.parametrize("stop_time, expected", [
    (20.0, [0, 4, 8, 12, 16, 20]),          # the paper's instants, as before
    (30.0, [0, 6, 12, 18, 24, 30]),
    (60.0, [0, 12, 24, 36, 48, 60]),        # the marks reach the end of a long run
])
def test_formation_snapshots_spread_over_the_run(stop_time, expected):
    data, pairs = _run(stop_time, [("follower1", "leader", 2.0, math.pi / 4, 2.0, math.pi / 4, 1.0)])
    fig = report.trajectories_figure(data, pairs)
    try:
        labels = [a.get_text() for a in fig.axes[0].texts]
        assert labels == [f"t = {v:g} s" for v in expected]
        dashed = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--" and len(ln.get_xdata()) == 2]
        assert len(dashed) == len(expected)           # one leader-follower segment per instant
    finally:
        plt.close(fig)


def test_snapshots_at_one_place_share_a_label():
    # one lap of the 40 s circle: the leader is back at its start at t = 40 s
    data, pairs = _run(40.0, [("follower1", "leader", 2.0, math.pi / 4, 2.0, math.pi / 4, 1.0)])
    fig = report.trajectories_figure(data, pairs)
    try:
        labels = [a.get_text() for a in fig.axes[0].texts]
        assert labels == ["t = 0, 40 s", "t = 8 s", "t = 16 s", "t = 24 s", "t = 32 s"]
    finally:
        plt.close(fig)


def test_followers_have_distinct_colours_up_to_the_legend_limit():
    followers = [(f"follower{i}", "leader", 2.0, 0.1 * i, 2.0, 0.1 * i, 1.0)
                 for i in range(1, report.MAX_LEGEND + 1)]
    data, pairs = _run(10.0, followers, curved=False)
    fig = report.trajectories_figure(data, pairs)
    try:
        colours = {ln.get_label(): ln.get_color() for ln in fig.axes[0].lines
                   if ln.get_label().startswith("follower")}
        assert len(colours) == report.MAX_LEGEND == len(set(colours.values()))
        assert "black" not in colours.values()
    finally:
        plt.close(fig)


def _zoom_panels(fig):
    """The two zoom axes (right column) of Fig. 2: rho row, phi row."""
    return fig.axes[1], fig.axes[3]


def _check_zoom_contains_the_settled_data(ax, tol):
    lo, hi = ax.get_ylim()
    assert lo == -hi and hi >= 2 * tol                  # the band is always seen
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("follower")]
    assert lines
    for ln in lines:
        t, e = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        outside = np.flatnonzero(np.abs(e) > tol)
        if len(outside) and outside[-1] < len(t) - 1:
            settled = t > t[outside[-1]]               # from its settling time on
        else:
            settled = np.ones_like(t, bool)            # in the band throughout, or never settles
        assert np.all(np.abs(e[settled]) <= hi), ln.get_label()
    return hi


def test_error_zoom_contains_a_curved_run_that_never_settles():
    # constant errors of 0.15 m and 0.08 rad (a circle the controller does not close on)
    data, pairs = _run(60.0, [("follower1", "leader", 2.15, math.pi / 4 + 0.08, 2.0, math.pi / 4, None),
                              ("follower2", "leader", 1.9, -math.pi / 4, 2.0, -math.pi / 4, None)])
    fig = report.errors_figure(data, pairs)
    try:
        rho_ax, phi_ax = _zoom_panels(fig)
        assert _check_zoom_contains_the_settled_data(rho_ax, RHO_TOLERANCE) >= 0.15
        assert _check_zoom_contains_the_settled_data(phi_ax, PHI_TOLERANCE) >= 0.08
        # not more than a margin above the data: it is still a zoom on it
        assert rho_ax.get_ylim()[1] <= 1.25 * 0.15 and phi_ax.get_ylim()[1] <= 1.25 * 0.08
    finally:
        plt.close(fig)


def test_error_zoom_of_a_settled_run_is_the_band():
    data, pairs = _run(20.0, [("follower1", "leader", 1.0, 0.5, 2.0, math.pi / 4, 1.0),
                              ("follower2", "leader", 3.0, -1.2, 2.0, -math.pi / 4, 1.5)],
                       curved=False)
    fig = report.errors_figure(data, pairs)
    try:
        rho_ax, phi_ax = _zoom_panels(fig)
        assert rho_ax.get_ylim() == (-2 * RHO_TOLERANCE, 2 * RHO_TOLERANCE)
        assert phi_ax.get_ylim() == (-2 * PHI_TOLERANCE, 2 * PHI_TOLERANCE)
        assert rho_ax.get_title() == "Zoom, t >= 10 s"
    finally:
        plt.close(fig)


def test_error_zoom_of_a_short_run_is_its_second_half():
    data, pairs = _run(5.0, [("follower1", "leader", 2.5, 0.5, 2.0, math.pi / 4, 1.0)])
    fig = report.errors_figure(data, pairs)
    try:
        rho_ax, phi_ax = _zoom_panels(fig)
        assert rho_ax.get_title() == "Zoom, t >= 2.5 s"
        _check_zoom_contains_the_settled_data(rho_ax, RHO_TOLERANCE)
        _check_zoom_contains_the_settled_data(phi_ax, PHI_TOLERANCE)
    finally:
        plt.close(fig)


def test_table_keeps_its_columns_when_nothing_settles():
    m = {"final_rho_error": 0.128, "final_phi_error": 0.062, "rms_rho_error": 0.128,
         "rms_phi_error": 0.062, "max_rho_error": 0.128, "max_phi_error": 0.062,
         "settling_time_rho": None, "settling_time_phi": None, "requirement_met": False}
    settled = dict(m, settling_time_rho=8.145, settling_time_phi=7.019, requirement_met=True)
    lines = report.format_table({"follower1": m, "follower2": settled}).splitlines()
    head, never, ok = lines[0], lines[2], lines[3]
    assert never.index("NOT met") == ok.index("met") == head.index("requirement")
    assert never.split()[-3:] == ["-", "NOT", "met"] and never.split().count("-") == 2


def _overlaps(boxes):
    return [(a, b) for i, (a, ba) in enumerate(boxes) for b, bb in boxes[i + 1:]
            if ba.x0 < bb.x1 and bb.x0 < ba.x1 and ba.y0 < bb.y1 and bb.y0 < ba.y1]


@pytest.mark.parametrize("low, high", [(3e-6, 4e-5), (1.2e-5, 3.5e-5), (1e-9, 1e-2)])
def test_sweep_histogram_tick_labels_do_not_overlap(monkeypatch, tmp_path, low, high):
    from formation_fmu.studies import sweep_table as sweep
    rng = np.random.default_rng(1)
    rows = [{"status": "ok", "worst.settling_time": 8.548 + 0.01 * rng.random(),
             "worst.final_rho_error": float(np.exp(rng.uniform(np.log(low), np.log(high)))),
             "worst.final_phi_error": float(np.exp(rng.uniform(np.log(low), np.log(high))))}
            for _ in range(40)]
    kept, close = [], plt.close
    monkeypatch.setattr(plt, "close", kept.append)          # the figure stays to be read
    sweep.plot_distributions({k: [r[k] for r in rows] for k in rows[0]},
                             tmp_path / "distributions.png", "paper")
    fig = kept[-1]
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            lo, hi = ax.get_xlim()
            ticks = [tk for tk in ax.xaxis.get_major_ticks() + ax.xaxis.get_minor_ticks()
                     if tk.label1.get_visible() and tk.label1.get_text()
                     and min(lo, hi) <= tk.get_loc() <= max(lo, hi)]
            boxes = [(tk.label1.get_text(), tk.label1.get_window_extent(renderer)) for tk in ticks]
            assert len(boxes) >= 2, (ax.get_xlabel(), [b[0] for b in boxes])
            assert _overlaps(boxes) == [], ax.get_xlabel()
            ylabels = [tk.label1.get_text() for tk in ax.yaxis.get_major_ticks() if tk.label1.get_text()]
            assert all(float(s.replace("\N{MINUS SIGN}", "-")).is_integer() for s in ylabels)   # run counts
    finally:
        close(fig)
