"""Data collection: distributions, drop-and-count, determinism, file round trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wncs_apps.training.collect import (PRESETS, CollectConfig, collect, load_dataset, preset,
                              random_actions, save_dataset)
from wncs_mj.errors import ConfigError, DatasetError
from wncs_mj.plants import load_plant
from wncs_apps.cli import main


@pytest.fixture(scope="module")
def cubic():
    return load_plant("double_pendulum_cubic")


@pytest.fixture(scope="module")
def small(cubic):
    return collect(cubic, 300, 20, seed=5, progress=False, batch_size=128)


def test_dataset_is_real_physics_within_bounds(cubic, small):
    x, u = small.states, small.actions
    assert x.shape == (300, 21, 4) and u.shape == (300, 20, 2)
    assert x.dtype == np.float64 and u.dtype == np.float64
    np.testing.assert_array_equal(cubic.rollout(x[:, 0], u), x)
    assert not cubic.is_diverged(x).any()
    half = 1.5 * (cubic.initial_state_high - cubic.initial_state_low)  # widened 3x
    assert np.all(np.abs(x[:, 0] - cubic.target_state) <= half + 1e-12)
    assert np.abs(x[:, 0]).max() > 0.05  # beyond the evaluation box of 0.03
    m = small.meta
    assert m["n_trajectories"] == 300 and m["plant_sha256"] == cubic.file_sha256
    assert m["dropped"] == m["dropped_nonfinite"] + m["dropped_beyond_bound"]
    assert m["n_trajectories"] + m["dropped"] == m["attempted"]


def test_actions_cover_limits_fold_and_equilibrium(cubic):
    rng = np.random.default_rng(0)
    u = random_actions(cubic, rng, 4000, 50, CollectConfig())
    assert np.all(u >= cubic.control_low) and np.all(u <= cubic.control_high)
    assert (np.abs(u) > 1.0).mean() > 0.1          # the cubic's fold beyond |u| = 1
    assert np.abs(u).max() > 1.95                  # reaches the limits
    near = np.abs(u - cubic.holding_control) < 0.2
    assert near.mean() > 0.2                       # dense about the equilibrium input
    # Half the trajectories are temporally correlated (AR(1), rho = 0.9), half i.i.d.
    e = u - u.mean(axis=1, keepdims=True)
    lag1 = (e[:, 1:] * e[:, :-1]).sum(axis=(1, 2)) / (e**2).sum(axis=(1, 2))
    assert 0.35 < (lag1 > 0.5).mean() < 0.65
    assert 0.35 < (np.abs(lag1) < 0.3).mean() < 0.65


def test_same_seed_same_data_any_thread_count(cubic, small):
    one = load_plant("double_pendulum_cubic", nthread=1)
    again = collect(one, 300, 20, seed=5, progress=False, batch_size=128)
    np.testing.assert_array_equal(again.states, small.states)
    np.testing.assert_array_equal(again.actions, small.actions)
    other = collect(cubic, 300, 20, seed=6, progress=False, batch_size=128)
    assert not np.array_equal(other.states[:, 0], small.states[:, 0])


def test_diverged_rollouts_are_dropped_and_counted(cubic):
    ds = collect(cubic, 100, 30, seed=0, progress=False, max_attempts_factor=4)
    assert ds.meta["dropped_beyond_bound"] > 0       # 0.6 s: many fall
    assert not cubic.is_diverged(ds.states).any()
    assert ds.states.shape[0] == ds.meta["n_trajectories"] == 100
    with pytest.raises(DatasetError, match="would work: --steps"):
        collect(cubic, 50, 300, seed=0, progress=False, max_attempts_factor=1)
    keep_all = collect(cubic, 20, 300, seed=0, progress=False, divergence_factor=math.inf)
    assert keep_all.states.shape == (20, 301, 4)
    assert cubic.is_diverged(keep_all.states).any(axis=1).all()  # they all fall
    assert np.isfinite(keep_all.states).all()


def test_presets_are_data():
    assert preset("paper").n_trajectories == 5000 and preset("paper").n_steps == 2000
    assert preset("paper").divergence_factor == math.inf
    q = preset("quick")
    assert q.n_trajectories * q.n_steps <= 200_000 and q.n_steps * 0.02 <= 0.5
    assert set(PRESETS) == {"quick", "paper"}
    assert preset("quick", n_steps=7, seed=None).n_steps == 7
    with pytest.raises(ConfigError, match="state_widen"):
        CollectConfig(state_widen=0.5)


def test_save_load_round_trip_and_plant_check(tmp_path, cubic, small):
    path = tmp_path / "d.npz"
    save_dataset(path, small)
    back = load_dataset(path, plant=cubic)
    np.testing.assert_array_equal(back.states, small.states)
    assert back.meta == json.loads(json.dumps(small.meta))
    with pytest.raises(DatasetError, match="collected on 'double_pendulum_cubic'"):
        load_dataset(path, plant=load_plant("double_pendulum_tanh"))
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]  # no temp file left


def test_cli_collect_writes_dataset(tmp_path, capsys):
    out = tmp_path / "cp.npz"
    rc = main(["collect", "--plant", "cartpole", "--trajectories", "40", "--steps", "10",
               "--seed", "3", "--out", str(out), "--no-progress"])
    assert rc == 0
    ds = load_dataset(out, plant=load_plant("cartpole"))
    assert ds.states.shape == (40, 11, 4) and ds.meta["seed"] == 3
    assert "kept 40" in capsys.readouterr().out


def corner_share(u: np.ndarray, threshold: float) -> float:
    """Share of samples (trajectory, step) with every input's |u_i| above ``threshold``."""
    return float(np.mean(np.all(np.abs(u) > threshold, axis=2)))


def test_corner_fraction_covers_the_corners_and_zero_draws_nothing_more(cubic):
    default = random_actions(cubic, np.random.default_rng(3), 2000, 25, CollectConfig())
    rng0 = np.random.default_rng(3)
    zero = random_actions(cubic, rng0, 2000, 25, CollectConfig(corner_fraction=0.0))
    np.testing.assert_array_equal(zero, default)
    # corner_fraction 0 draws nothing more: the generator is where the default leaves it
    rng_d = np.random.default_rng(3)
    random_actions(cubic, rng_d, 2000, 25, CollectConfig())
    assert rng0.random() == rng_d.random()
    box = random_actions(cubic, np.random.default_rng(3), 2000, 25, CollectConfig(corner_fraction=0.5))
    assert np.all(box >= cubic.control_low) and np.all(box <= cubic.control_high)
    # the default reaches the corners (both |u_i| > 1 on [-2, 2]) rarely, the box draws often:
    # half the trajectories uniform over the box put 0.5 x 1/4 of their samples there
    assert corner_share(default, 1.0) < 0.06
    assert 0.12 < corner_share(box, 1.0) < 0.18
    assert corner_share(box, math.sqrt(3.0)) > 5 * corner_share(default, math.sqrt(3.0))


def test_corner_fraction_is_recorded_and_validated(cubic):
    ds = collect(cubic, 50, 10, seed=0, progress=False, corner_fraction=0.5)
    assert ds.meta["config"]["corner_fraction"] == 0.5
    assert "whole box" in ds.meta["action_distribution"]
    assert "whole box" not in collect(cubic, 50, 10, seed=0, progress=False).meta["action_distribution"]
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="corner_fraction"):
            CollectConfig(corner_fraction=bad)


def test_the_dataset_records_which_float64_ufuncs_made_it() -> None:
    """The cubic plants' bytes depend on numpy's float64 ``power`` (SVML on AVX512, libm
    elsewhere), so every dataset says which one this machine ran."""
    from wncs_apps.training.collect import collect
    from wncs_mj.numerics import AVX512_KIND, BASELINE_KIND, float64_ufunc_kind
    from wncs_mj.plants import load_plant

    ds = collect(load_plant("double_pendulum_cubic"), 4, 5, seed=0, progress=False)
    assert ds.meta["float64_ufunc_kind"] == float64_ufunc_kind() in (AVX512_KIND, BASELINE_KIND)
