"""nonaffine_map: its cells' verdict, file layout and config checks (no closed loop here;
the tiny preset runs in test_experiments)."""

from __future__ import annotations

import pytest

from wncs_apps.eval.experiments import nonaffine_map as nm
from wncs_apps.eval.paper_numbers import match_verdicts
from wncs_mj import CHECKPOINTS_DIR, MODELS_DIR
from wncs_mj.errors import ConfigError


def row(u: float, method: str, total: float, lo: float, hi: float, bounded: float = 1.0,
        link: str = "perfect", decode: str = "network", feedforward: str = "equilibrium") -> dict:
    return {"u_max": u, "initial_box_scale": 1.0, "link": link, "decode": decode,
            "feedforward": feedforward, "method": method,
            "bounded_share": bounded, "total_cost": total, "total_cost_ci_low": lo,
            "total_cost_ci_high": hi}


def test_verdict_names_cells_where_it_holds_and_fails() -> None:
    rows = [  # U 1: proposed clearly lowest; U 2: DKUC clearly below; U 3: overlap
        row(1, "proposed", 0.1, 0.09, 0.11), row(1, "dkac", 5, 4, 6), row(1, "dkuc", 7, 6, 8),
        row(2, "proposed", 3, 2.9, 3.1), row(2, "dkac", 5, 4, 6), row(2, "dkuc", 1, 0.9, 1.1),
        row(3, "proposed", 1, 0.5, 1.5), row(3, "dkac", 1.2, 0.8, 1.6), row(3, "dkuc", 5, 4, 6),
        row(1, "oracle", 0.05, 0.04, 0.06),
    ]
    (v,) = nm._range_verdicts(rows)  # every range pooled
    assert v.startswith("does not hold in every cell:")
    assert "in 1 of 3 testable cells" in v
    assert "holds in U_max 1, box x1, perfect, network, equilibrium" in v
    assert "fails in U_max 2, box x1, perfect, network, equilibrium" in v
    assert "not shown in U_max 3, box x1, perfect, network, equilibrium" in v
    # the claim mapped over the input range: one verdict per U_max, and the map decides
    mapped = nm.claim_verdicts(rows)
    assert [m.split(":")[0] for m in mapped] == ["holds [U_max = 1]", "does not hold [U_max = 2]",
                                                 "does not hold [U_max = 3]"]
    paired, rest = match_verdicts("nonaffine_map", mapped)
    assert paired[0][1] == mapped and rest == []
    from wncs_apps.eval.paper_numbers import DEPENDS, claim_status

    assert claim_status(mapped) == DEPENDS


def test_the_mechanism_statement_says_whether_the_baselines_diverge_or_pay_in_transmissions() -> None:
    def mech(r: dict, bounded: float, control: float, sc: float, forced: float) -> dict:
        return {**r, "bounded_share": bounded, "control_cost": control, "sc_per_step": sc,
                "error_bound_share": forced, "clip_share": 0.6}

    paying = [mech(row(3, "proposed", 0.1, 0.09, 0.11), 1.0, 0.002, 0.1, 0.0),
              mech(row(3, "dkac", 0.9, 0.85, 0.95), 1.0, 0.012, 0.9, 0.88),
              mech(row(3, "dkuc", 0.88, 0.8, 0.9), 1.0, 0.010, 0.94, 0.94),
              mech(row(2, "proposed", 3, 2.9, 3.1), 1.0, 0.0, 0.1, 0.0),  # a cell where it fails: left out
              mech(row(2, "dkac", 1, 0.9, 1.1), 0.0, 900.0, 1.0, 1.0),
              mech(row(2, "dkuc", 1, 0.9, 1.1), 0.0, 900.0, 1.0, 1.0)]
    (s,) = nm.mechanism_statement(paying)
    assert s.startswith("mechanism: in the 1 cell(s) where only the proposed method is low, the baselines stay "
                        "bounded and pay in transmissions")
    assert "dkac: bounded 1, control cost 0.012 (paper 114.04), 0.9 transmissions per step, 88% of steps" in s
    assert [v.split(":")[0] for v in nm.claim_verdicts(paying)] == ["does not hold [U_max = 2]", "holds [U_max = 3]"]
    diverging = [dict(r, bounded_share=0.1 if r["method"] != "proposed" else 1.0) for r in paying[:3]]
    (s,) = nm.mechanism_statement(diverging)
    assert "the baselines diverge, as in the paper" in s
    assert nm.mechanism_statement(paying[3:]) == []  # no cell holds: nothing to explain


def test_unbounded_proposed_fails_and_all_diverged_is_not_testable() -> None:
    rows = [row(1, "proposed", 0.1, 0.09, 0.11, bounded=0.2), row(1, "dkac", 5, 4, 6),
            row(1, "dkuc", 7, 6, 8)]
    assert nm.claim_verdicts(rows)[0].startswith("does not hold:")
    dead = [row(1, m, 9, 8, 10, bounded=0.0) for m in ("proposed", "dkac", "dkuc")]
    assert nm.claim_verdicts(dead)[0].startswith("not testable here: every run diverged")
    ok = [row(1, "proposed", 0.1, 0.09, 0.11), row(1, "dkac", 5, 4, 6), row(1, "dkuc", 7, 6, 8)]
    assert nm.claim_verdicts(ok)[0].startswith("holds:")


def test_layout_of_variants_and_checkpoints() -> None:
    cfg = nm.Config()
    assert [nm.u_tag(u) for u in cfg.u_maxes] == ["1", "1p5", "2", "3"]
    assert nm.plant_for(cfg, 1.5) == str(MODELS_DIR / "nonaffine_map" / "double_pendulum_cubic_u1p5.xml")
    assert nm.checkpoints_for(cfg, 3.0) == CHECKPOINTS_DIR / "nonaffine_map" / "u3"
    folders, methods, root = nm.checkpoints_read(cfg)
    assert root == CHECKPOINTS_DIR / "nonaffine_map" and folders == ["u1", "u1p5", "u2", "u3"]
    shipped = nm.Config(plant_pattern="double_pendulum_cubic", checkpoint_pattern="double_pendulum_cubic")
    assert nm.plant_for(shipped, 2.0) == "double_pendulum_cubic"


def test_feedforward_cells_are_judged_apart() -> None:
    """The same U_max / box / link / decode under the two feed-forwards: two cells."""
    rows = [row(2, "proposed", 0.1, 0.09, 0.11), row(2, "dkac", 5, 4, 6), row(2, "dkuc", 7, 6, 8),
            row(2, "proposed", 3, 2.9, 3.1, feedforward="plain"), row(2, "dkac", 5, 4, 6, feedforward="plain"),
            row(2, "dkuc", 1, 0.9, 1.1, feedforward="plain")]
    (v,) = nm.claim_verdicts(rows)
    assert "in 1 of 2 testable cells" in v
    assert "holds in U_max 2, box x1, perfect, network, equilibrium" in v
    assert "fails in U_max 2, box x1, perfect, network, plain" in v


def test_tiny_run_has_the_feedforward_axis(tmp_path) -> None:
    """A tiny closed-loop map over both feed-forwards: the CSV column, a verdict cell per
    feed-forward, the oracle once (``-``), and the figure."""
    import csv

    from wncs_mj.loop import EvaluationConfig

    cfg = nm.Config(evaluation=EvaluationConfig(sims=2, steps=6, nc=2), u_maxes=(2.0,), boxes=(1.0,),
                    decodes=("network",), links=("perfect",), seeds=2,
                    plant_pattern="double_pendulum_cubic", checkpoint_pattern="double_pendulum_cubic")
    res = nm.run(cfg, tmp_path, progress=False)
    with open(tmp_path / "nonaffine_map.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    got = {(r["method"], r["feedforward"]) for r in rows}
    assert got == {(m, f) for m in ("proposed", "dkac", "dkuc") for f in ("equilibrium", "plain")} | {
        ("oracle", "-")}
    assert all(0.0 <= float(r["clip_share"]) <= 1.0 for r in rows)
    (v,) = res.verdicts
    assert "network, equilibrium (" in v and "network, plain (" in v
    assert (tmp_path / "nonaffine_map.png").is_file()
    assert any(k.endswith("/plain/proposed/bounded_share") for k in res.summary)


@pytest.mark.parametrize("bad, needle", [({"decodes": ("exact",)}, "exact"),
                                         ({"feedforwards": ("zero",)}, "zero"),
                                         ({"links": ("wifi",)}, "wifi"),
                                         ({"u_maxes": (0.0,)}, "u_maxes"),
                                         ({"seeds": 0}, "seeds")])
def test_bad_config_is_refused(bad: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        nm.Config(**bad)


def test_a_plant_whose_range_is_not_u_max_is_refused() -> None:
    with pytest.raises(ConfigError, match="not \\+-1"):
        nm.check_plant_range("double_pendulum_cubic", 1.0)
