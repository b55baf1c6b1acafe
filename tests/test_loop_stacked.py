"""Stacked evaluations (``run_stacked``): several evaluations of one method that differ
only in the randomness (seed, initial box, noise level) and the links (SNR, path loss,
outage, K-factor) run as one batch and give each evaluation's own trace and metrics bit
for bit (a simulation's bits do not depend on the batch it runs in: ``MIN_BATCH_ROWS``;
the links take their powers per simulation)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, prepare_evaluation, run_evaluation
from wncs_mj.loop.closed_loop import STACKABLE_SETTINGS, build_loop_controller, run_stacked, stack_signature
from wncs_mj.loop.trace import TRACE_FIELDS
from wncs_mj.plants import load_plant

CASES = [("oracle", "network", {}), ("proposed", "network", {}), ("dkac", "network", {"ca_delay_steps": "1"}),
         ("proposed", "projection", {}), ("dkuc", "projection", {"sc_delay_steps": "uniform(0, 2)"}),
         ("proposed", "network", {"plant": "cartpole"}), ("dkac", "network", {"plant": "cartpole"})]
"""(method, decode, settings): the cart-pole's one-input networks have one-output layers."""


LINKS = [{}, {"snr_db": 35.0, "kappa": 3.0, "V": 4.0, "force_ca_failures": 5, "ca_failure_start": 10},
         {"path_loss_db": 20.0, "outage": 0.05, "delta": 0.05, "lam": 2.0, "force_ca_failures": 8,
          "ca_failure_start": 20}]
"""Link, scheduler and failure settings of the three stacked evaluations: their powers, V,
delta and forced CA failure windows differ per simulation."""


def _setups(method: str, decode: str, extra: dict, sims: int = 3, links: bool = False) -> tuple[list, list]:
    base = EvaluationConfig(**{"plant": "double_pendulum_cubic", **extra}, methods=(method,), sims=sims, steps=60,
                            seed=0, decode=decode)
    cfgs = [dataclasses.replace(base, seed=s, initial_box_scale=b, noise_std=n, sims=sims + s,
                                **(LINKS[s] if links else {}))
            for s, b, n in ((0, 1.0, base.noise_std), (1, 2.0, base.noise_std), (2, 1.0, 3 * base.noise_std))]
    plant = load_plant(base.plant)
    ctl = build_loop_controller(base, plant, method)
    return cfgs, [prepare_evaluation(c, plant=plant, controllers={method: ctl}) for c in cfgs]


@pytest.mark.parametrize("links", [False, True], ids=["same-links", "links-per-row"])
@pytest.mark.parametrize("method,decode,extra", CASES)
def test_stacked_evaluations_equal_their_own_runs_bit_for_bit(method: str, decode: str, extra: dict,
                                                              links: bool) -> None:
    cfgs, setups = _setups(method, decode, extra, links=links)
    if links:  # the case under test: three different SC powers in one batch
        assert len({s.links.sc_power_w for s in setups}) == 3
    alone = [run_evaluation(s, progress=False) for s in _setups(method, decode, extra, links=links)[1]]
    stacked = run_stacked(setups)
    assert len(stacked) == len(cfgs)
    for cfg, a, b in zip(cfgs, alone, stacked):
        assert b.config == cfg and b.traces[method].sims == cfg.sims
        ta, tb = a.traces[method], b.traces[method]
        assert ta.stored_steps == tb.stored_steps and ta.steps == tb.steps
        for f in TRACE_FIELDS:
            assert np.array_equal(getattr(ta, f), getattr(tb, f), equal_nan=True), (method, decode, f)
        assert a.metrics[method].keys() == b.metrics[method].keys()
        for k, v in a.metrics[method].items():
            assert v == b.metrics[method][k] or (np.isnan(v) and np.isnan(b.metrics[method][k])), k
        assert np.array_equal(a.stabilised[method], b.stabilised[method])


def test_stacking_refuses_settings_beyond_the_randomness() -> None:
    assert set(STACKABLE_SETTINGS) == {"seed", "initial_box_scale", "noise_std", "sims", "snr_db", "path_loss_db",
                                       "outage", "kappa", "tx_power_w", "noise_psd_dbm_per_hz", "bandwidth_hz",
                                       "V", "delta", "lam", "ca_failure_start", "force_ca_failures"}
    cfgs, setups = _setups("oracle", "network", {})
    other = prepare_evaluation(dataclasses.replace(cfgs[0], battery_j=3.0), plant=setups[0].plant,
                               controllers=dict(setups[0].controllers))
    assert stack_signature(other.config) != stack_signature(cfgs[0])
    with pytest.raises(ConfigError, match="setup 1 does not stack with the first: settings beyond seed"):
        run_stacked([setups[0], other])
    fresh = prepare_evaluation(cfgs[1], plant=setups[0].plant)  # its own controller object
    with pytest.raises(ConfigError, match="another controller object"):
        run_stacked([setups[0], fresh])
    with pytest.raises(ConfigError, match="no setups"):
        run_stacked([])
