"""Every experiment figure, drawn from small synthetic tables, checked on its artist tree:
labelled axes, log scales where the quantity is logarithmic, the number of series, the
stabilised-fraction panel beside every belief cost, and mathtext that renders."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "disable")

from wncs_apps.eval import figures as F  # noqa: E402
from wncs_apps.eval.experiments import (battery_usage_k, battery_usage_snr, consecutive_ca_failure,  # noqa: E402
                              poly_error_vs_real_error, stat_no_of_a, total_cost, totalcost_k)



def _cfg(cls: type, **settings: object) -> object:
    """An experiment Config from flat settings (loop settings go into its evaluation)."""
    from wncs_apps.eval.experiments.base import with_evaluation

    return with_evaluation(cls, settings)

def _pct(prefix: str, v: float) -> dict[str, float]:
    lo, mid, hi = F.pcols(prefix)
    return {lo: 0.8 * v, mid: v, hi: 1.3 * v}


def _check_labels(fig: plt.Figure) -> None:
    for ax in fig.axes:
        assert ax.get_xlabel().strip(), f"panel {ax.get_title()!r} has no x label"
        assert ax.get_ylabel().strip(), f"panel {ax.get_title()!r} has no y label"
        assert ax.get_title().strip() or ax.get_legend() is not None
    fig.canvas.draw()  # mathtext that does not parse raises here


def _stabilised(fig: plt.Figure) -> list:
    return [ax for ax in fig.axes if F.STABILISED_TITLE in ax.get_title()]


def _series(ax) -> int:
    return len([ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")])


def test_percentiles_and_coincidence() -> None:
    assert F.percentiles([1, 2, 3, np.nan, 4, 5]) == pytest.approx([1.4, 3.0, 4.6])
    assert all(np.isnan(F.percentiles([np.nan])))
    assert F.coincidence([[1.0, 2.0], [1.0, 2.02]]) == pytest.approx(0.02 / 2.02)
    assert F.coincidence([[1.0, 2.0], [2.0, 2.0]]) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        F.label(plt.figure().add_subplot(), "", "y")


def test_total_cost_figure() -> None:
    cfg = _cfg(total_cost.Config, sims=3, steps=10)
    rows = []
    for p in cfg.plants:
        for m, tc in (("dkac", 0.2), ("dkuc", 0.1), ("proposed", 0.1), ("oracle", 0.1),
                      ("proposed_perfect_comms", 1.0)):
            rows.append({"plant": p, "method": m, "total_cost": tc, "control_cost": 1e-3,
                         "true_cost": 2e-3, "stabilised_fraction": 0.5,
                         **_pct("total_cost", tc), **_pct("control_cost", 1e-3)})
    fig = total_cost.figures_for({"total_cost": rows}, cfg)["total_cost"]
    _check_labels(fig)
    a, b, c, d = fig.axes[:4]
    assert a.get_yscale() == b.get_yscale() == c.get_yscale() == "log"
    # the references have their own panel: perfect comms never squashes the compared methods
    assert [t.get_text() for t in a.get_legend().get_texts()] == ["paper's value", "dkac", "dkuc", "proposed"]
    assert [t.get_text() for t in b.get_legend().get_texts()] == ["oracle", "proposed_perfect_comms"]
    # the paper's printed total costs, one black bar each (tanh x 3, cartpole x 3, cubic proposed)
    from wncs_apps.eval.paper_numbers import paper_numbers_for
    printed = {p.value for p in paper_numbers_for("total_cost") if p.key.endswith("/total_cost")
               and p.key.split("/")[0] in cfg.plants}
    marks = next(line for line in a.get_lines() if line.get_label() == "paper's value")
    assert set(map(float, marks.get_ydata())) == printed
    assert len(a.containers) == 3  # errorbars = percentile whiskers
    assert _stabilised(fig) == [d]
    assert len(d.patches) == 5 * len(cfg.plants)
    plt.close(fig)


def test_poly_error_figure_labels_every_aoi_panel_and_colours_saturated_plans() -> None:
    cfg = _cfg(poly_error_vs_real_error.Config, samples=100, betas=(5, 10))
    rng = np.random.default_rng(0)
    rows = [{"beta": b, "x_norm": float(x), "real_error": float(x * b), "approx_error": float(x * b),
             "plan_saturated": int(i % 3 == 0)} for b in (5, 10) for i, x in enumerate(rng.random(30))]
    deg = [{"degree": d, "holdout_rmse": v, "holdout_r2": 0.5, "gap_to_best_pct": g,
            **F.percentile_columns("gap_to_best_pct_splits", [g, g + 1]), "selection_tolerance_pct": 1.0}
           for d, v, g in ((1, 0.05, 20.0), (2, 0.0415, 1.5), (3, 0.041, 0.0))]
    fig = poly_error_vs_real_error.figures_for({"poly_error_vs_real_error": rows, "degrees": deg},
                                               cfg)["poly_error_vs_real_error"]
    _check_labels(fig)
    assert len(fig.axes) == 3
    for ax in fig.axes[1:]:
        assert "prediction error" in ax.get_ylabel()
        assert len(ax.collections) == 2  # unsaturated and saturated real errors
    assert "%" in fig.axes[0].get_ylabel()
    plt.close(fig)


def test_consecutive_ca_failure_figure() -> None:
    cfg = _cfg(consecutive_ca_failure.Config, sims=3)
    rows = [{"policy": p, "failures": k, "control_cost_mean": 1e-3 * (1 + k), "control_cost_std": 0.0,
             "true_cost": 1e-3 * (1 + k), "ca_failures": k, "stabilised_fraction": 1.0 - k / 50,
             "diverged_fraction": 0.0, **_pct("control_cost", 1e-3 * (1 + k))}
            for p, _ in consecutive_ca_failure.POLICIES for k in cfg.failures]
    fig = consecutive_ca_failure.figures_for({"consecutive_ca_failure": rows}, cfg)["consecutive_ca_failure"]
    _check_labels(fig)
    a, b = fig.axes[:2]
    assert a.get_yscale() == "log" and b.get_yscale() == "log"
    assert "belief" in a.get_title()
    assert len(a.collections) == 3  # one percentile band per policy
    assert _series(a) == 3
    assert len(_stabilised(fig)) == 1
    plt.close(fig)


def _stat_tables(cfg: stat_no_of_a.Config) -> dict[str, list[dict]]:
    table = [{"outage": o, "peak_aoi_mean": 20.0, "peak_aoi_var": 1.0, "sc_per_1000_steps": 50.0,
              "sc_transmissions": 50.0, "diverged_fraction": 0.1, "stabilised_fraction": 0.9}
             for o in cfg.outages]
    per_step = [{"outage": o, "step": t, "scheduled_fraction": 0.5, "cumulative_transmissions": t}
                for o in cfg.outages for t in range(5)]
    window = [{"outage": o, "step": t, "scheduled": int(t % 20 == 0), "delivered": int(t % 40 == 0),
               "aoi": float(1 + t % 20), "diverged_at": 150 if o == cfg.outages[-1] else -1}
              for o in cfg.outages for t in range(300)]
    return {"stat_no_of_a": table, "a_vs_time": per_step, "window": window}


def test_stat_no_of_a_is_a_plot_with_the_papers_values() -> None:
    cfg = _cfg(stat_no_of_a.Config, sims=3)
    figs = stat_no_of_a.figures_for(_stat_tables(cfg), cfg)
    fig = figs["stat_no_of_a"]
    _check_labels(fig)
    assert not any(ax.tables for ax in fig.axes)
    assert all(ax.get_xscale() == "log" for ax in fig.axes)
    assert "peak AoI" in fig.axes[0].get_ylabel() and "steps" in fig.axes[0].get_ylabel()
    assert _series(fig.axes[0]) == 3  # ours, the paper's and what its own scheduler gives (closed form)
    assert [line.get_label() for line in fig.axes[2].get_lines()][-1].startswith("paper's own scheduler")
    assert len(_stabilised(fig)) == 1
    for f in figs.values():
        plt.close(f)


def test_a_vs_time_shows_a_window_per_outage_with_mathtext() -> None:
    cfg = _cfg(stat_no_of_a.Config, sims=3)
    fig = stat_no_of_a.figures_for(_stat_tables(cfg), cfg)["a_vs_time"]
    _check_labels(fig)
    # one panel per distinct series: thresholds whose windows are identical share one
    # panel, its title listing them and saying so
    titles = [ax.get_title() for ax in fig.axes]
    listed = [float(v) for t in titles for v in t.split("=", 1)[1].split("(")[0].split(",")]
    assert sorted(listed) == sorted(cfg.outages)
    assert all(("identical" in t) == ("," in t.split("(")[0]) for t in titles)
    for ax in fig.axes:
        assert ax.get_title().startswith(r"$\tilde{O}$")
        assert ax.get_xlim()[1] >= 100  # many transmissions, not one
    assert any("diverged" in t.get_text() for t in fig.axes[-1].get_legend().get_texts())
    plt.close("all")


def _sweep_rows(param: str, values: tuple[float, ...], snrs: tuple[float, ...]) -> list[dict]:
    rows = []
    for v in values:
        for s in snrs:
            p = 1e-4 * 10 ** (s / 10)
            rows.append({param: v, "snr_db": s, "sc_packet_power_w": p, "least_power_w": p,
                         "least_power_w_no_path_loss": p * 1e-4, "sc_energy_j": 50 * p,
                         **_pct("sc_energy_j", 50 * p), "sc_transmissions": 50.0,
                         "battery_empty_fraction": float(s >= 40), "battery_min_j": 0.0,
                         "total_cost": 0.1, "log10_total_cost": -1.0, "true_cost": 1e-3,
                         "stabilised_fraction": 1.0 - float(s >= 40), "diverged_fraction": float(s >= 40),
                         **_pct("total_cost", 0.1)})
    return rows


@pytest.mark.parametrize("module,param,attr", [(battery_usage_snr, "delta", "deltas"),
                                               (battery_usage_k, "kappa", "kappas")])
def test_battery_figures_energy_in_joules_and_coinciding_curves(module, param: str, attr: str) -> None:
    snrs = (20.0, 30.0, 40.0)
    cfg = _cfg(module.Config, snr_dbs=snrs, sims=2)
    values = getattr(cfg, attr)
    fig = module.figures_for({module.NAME: _sweep_rows(param, values, snrs)}, cfg)[module.NAME]
    _check_labels(fig)
    ax1, ax2, ax3 = fig.axes[:3]
    assert "(W" in ax1.get_ylabel() and "(J" in ax2.get_ylabel()
    assert ax1.get_yscale() == "log" and ax2.get_yscale() == "log"
    # the battery capacity (J) is on the energy axis, never on the power axis
    assert not any("battery" in ln.get_label() for ln in ax1.get_lines())
    assert any("battery capacity" in ln.get_label() for ln in ax2.get_lines())
    # identical curves: a note says so and the markers are offset
    assert any("coincide" in t.get_text() for t in ax2.texts)
    xs = [tuple(np.round(ln.get_xdata(), 6)) for ln in ax2.get_lines() if not ln.get_label().startswith("_")
          and "battery" not in ln.get_label()]
    assert len(xs) == len(values) and len(set(xs)) == len(values)
    # where the battery runs empty and plants diverge is marked
    assert any("empty" in p.get_label() for p in ax2.patches)
    assert _stabilised(fig) == [ax3]
    assert any("diverged" in ln.get_label() for ln in ax3.get_lines())
    plt.close(fig)


def test_totalcost_k_true_cost_beside_belief_cost_and_steps() -> None:
    snrs = (20.0, 30.0, 40.0)
    cfg = _cfg(totalcost_k.Config, snr_dbs=snrs, sims=2)
    rows = _sweep_rows("kappa", cfg.kappas, snrs)
    fig = totalcost_k.figures_for({"totalcost_k": rows}, cfg)["totalcost_k"]
    _check_labels(fig)
    a, b, c = fig.axes[:3]
    assert a.get_yscale() == b.get_yscale() == "log"
    assert "true state" in b.get_title()
    assert _stabilised(fig) == [c]
    assert all(ln.get_drawstyle() == "steps-mid" for ln in c.get_lines())
    assert _series(a) == len(cfg.kappas)
    plt.close(fig)


@pytest.mark.parametrize("module,param,attr", [(battery_usage_snr, "delta", "deltas"),
                                               (totalcost_k, "kappa", "kappas")])
def test_all_diverged_is_said_once_not_drawn_per_series(module, param: str, attr: str) -> None:
    snrs = (20.0, 30.0, 40.0)
    cfg = _cfg(module.Config, snr_dbs=snrs, sims=2)
    rows = _sweep_rows(param, getattr(cfg, attr), snrs)
    for r in rows:
        r["stabilised_fraction"], r["diverged_fraction"] = 0.0, 1.0
    fig = module.figures_for({module.NAME: rows}, cfg)[module.NAME]
    c = fig.axes[2]
    labels = [t.get_text() for t in c.get_legend().get_texts()]
    assert labels.count("stabilised (every series)") == 1 and labels.count("diverged (every series)") == 1
    assert not any(lb.endswith((": stabilised", ": diverged")) for lb in labels)
    assert sum("diverged at every point" in t.get_text() for t in c.texts) == 1
    if module is totalcost_k:  # its costs are the cost of divergence, and it says so
        assert "what divergence costs" in fig._suptitle.get_text()
    plt.close(fig)


def test_redraw_from_stored_results(tmp_path) -> None:
    """Figures are rebuilt from ``<name>.result.json`` alone, with no closed loop."""
    import json

    cfg = _cfg(totalcost_k.Config, snr_dbs=(20.0, 40.0), sims=2)
    rows = _sweep_rows("kappa", cfg.kappas, cfg.snr_dbs)
    from wncs_apps.eval.experiments import base

    (tmp_path / "totalcost_k.result.json").write_text(json.dumps(
        {"config": base.config_dict(cfg), "tables": {"totalcost_k": rows}}))
    written = F.redraw(tmp_path, ["totalcost_k"])
    assert written == [tmp_path / "totalcost_k.png"]
    assert written[0].read_bytes()[:4] == b"\x89PNG"
