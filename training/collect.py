"""``wncs collect``: random-action rollouts of a plant into a dataset (.npz).

    wncs collect --plant double_pendulum_cubic --out data/cubic.npz [--preset quick|paper]
        [--trajectories N] [--steps T] [--seed S] [--threads K] [--no-progress]

Rollouts run through ``plant.rollout`` (``mujoco.rollout`` on all cores, one MjData per
thread) in batches of ``batch_size`` trajectories; a single ``numpy.random.Generator``
seeded with ``seed`` draws everything batch after batch, so the same seed gives the same
file whatever the thread count.

Initial states: uniform in the plant's initial-state box widened about its centre by
``state_widen`` (default 3x: data must cover the states a controller meets on its way in,
and a little beyond).

Actions (u before h, always inside the control limits): per trajectory an amplitude
``s ~ U(0.1, 1)`` and one of two noise kinds, half the trajectories each:
i.i.d. ``e_t ~ U(-1, 1)``, or an AR(1) ``a_t = rho a_{t-1} + sqrt(1 - rho^2) eps_t``
(``rho = 0.9``, a 0.2 s correlation time; unit-variance uniform innovations, times 0.5,
clipped to [-1, 1]). The noise ``s e_t`` is mapped around the holding control: ``u = u_hold
+ s e (u_high - u_hold)`` for ``e >= 0`` and ``u_hold + s e (u_hold - u_low)`` otherwise, so
small actions about the equilibrium input are dense and ``|e| = 1`` reaches the limits. For
the cubic (limits [-2, 2]) this covers the monotone branch and the fold beyond |u| = 1
where the torque falls and changes sign, which a learned decoder can otherwise stray into.

Divergence: these plants are unstable, and random actions make them fall within about
0.5 s (measured: median first divergence at step 31-41 for the pendulums, 19-24 for the
cartpole). A rollout that leaves ``divergence_factor * plant.divergence_bound`` (or is
non-finite) anywhere is dropped and counted, never written; batches are drawn until
``n_trajectories`` survive; exactly that many are written, or collection fails (as soon as
the survival seen shows ``max_attempts_factor * n_trajectories`` tries cannot suffice)
with settings that would work. ``kept + dropped == attempted`` in the meta.
Hence the ``quick`` preset uses short trajectories (25 steps = 0.5 s). The ``paper``
preset (5000 x 2000 steps, the paper's protocol) keeps every finite rollout
(``divergence_factor = inf``): all of them fall and swing through the hanging position.

File: ``states`` (N, T+1, D) float64, ``actions`` (N, T, D') float64, ``meta`` (JSON string),
written to a temporary file beside the target and moved into place (``os.replace``).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wncs_mj.atomic import atomic_write_bytes
from wncs_mj.validation import (check_fits_in_memory, check_int, check_output_path,
                                check_plant_spec, dataset_bytes)
from wncs_mj.errors import ConfigError, DatasetError
from wncs_mj.numerics import float64_ufunc_kind
from wncs_mj.plants import Plant, load_plant

__all__ = ["CollectConfig", "PRESETS", "Dataset", "collect", "collect_with_config",
           "load_dataset", "save_dataset", "random_actions", "initial_states",
           "add_arguments", "run"]


@dataclass(frozen=True)
class CollectConfig:
    """One collection run (see the module docstring for the distributions).

    Attributes:
        n_trajectories: trajectories to keep (N).
        n_steps: control steps per trajectory (T).
        seed: seed of the one ``numpy.random.Generator``.
        batch_size: trajectories per ``plant.rollout`` call (fixed, so results do not
            depend on the thread count).
        state_widen: initial-state box half-widths multiplied by this (>= 1).
        divergence_factor: drop rollouts leaving this multiple of the plant's divergence
            bound (``inf``: drop only non-finite rollouts).
        iid_fraction: share of trajectories with i.i.d. noise (the rest AR(1)).
        ar_rho: AR(1) coefficient per control step, in [0, 1).
        min_amplitude: lower end of the per-trajectory amplitude U(min_amplitude, 1).
        max_attempts_factor: at most this many times ``n_trajectories`` rollouts are tried.
        corner_fraction: share of trajectories whose noise is instead drawn i.i.d. per step
            and per input uniformly over the whole box ``[-1, 1]^D'`` at amplitude 1, so
            every combination of inputs is sampled, the box's corners included (the default
            draws reach the corners rarely: with a per-trajectory amplitude and
            independent inputs, both cubic inputs are past 1 in 4.3% of the quick samples).
            0 (default): no such trajectories and no extra random draws, the data of
            earlier releases bit for bit.
    """

    n_trajectories: int = 4000
    n_steps: int = 25
    seed: int = 0
    batch_size: int = 1000
    state_widen: float = 3.0
    divergence_factor: float = 1.0
    iid_fraction: float = 0.5
    ar_rho: float = 0.9
    min_amplitude: float = 0.1
    max_attempts_factor: int = 10
    corner_fraction: float = 0.0

    def __post_init__(self) -> None:
        check_int("n_trajectories", self.n_trajectories, 1)
        check_int("n_steps", self.n_steps, 1)
        check_int("seed", self.seed, 0)
        check_int("batch_size", self.batch_size, 1)
        check_int("max_attempts_factor", self.max_attempts_factor, 1)
        checks = [
            ("state_widen", self.state_widen, lambda v: math.isfinite(v) and v >= 1.0,
             "a finite number >= 1"),
            ("divergence_factor", self.divergence_factor, lambda v: v > 0, "a number > 0 or inf"),
            ("iid_fraction", self.iid_fraction, lambda v: 0.0 <= v <= 1.0, "a number in [0, 1]"),
            ("ar_rho", self.ar_rho, lambda v: 0.0 <= v < 1.0, "a number in [0, 1)"),
            ("min_amplitude", self.min_amplitude, lambda v: 0.0 <= v <= 1.0,
             "a number in [0, 1]"),
            ("corner_fraction", self.corner_fraction, lambda v: 0.0 <= v <= 1.0,
             "a number in [0, 1]"),
        ]
        for name, value, ok, accepted in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or math.isnan(value) or not ok(float(value)):
                raise ConfigError(f"{name} {value!r} is not accepted: accepted {accepted}")


PRESETS: dict[str, dict[str, Any]] = {
    # 100k transitions, under a second on two cores; 0.5 s trajectories stay up.
    "quick": dict(n_trajectories=4000, n_steps=25),
    # The paper's 5000 x 2000; every trajectory falls, only non-finite ones are dropped.
    "paper": dict(n_trajectories=5000, n_steps=2000, divergence_factor=math.inf),
}
"""Preset name -> CollectConfig fields (the rest take the dataclass defaults)."""


def preset(name: str, **overrides: Any) -> CollectConfig:
    """The named preset with non-None keyword ``overrides`` applied."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}: accepted {', '.join(PRESETS)}")
    fields = dict(PRESETS[name])
    fields.update({k: v for k, v in overrides.items() if v is not None})
    return CollectConfig(**fields)


@dataclass(frozen=True)
class Dataset:
    """states (N, T+1, D) float64, actions (N, T, D') float64 (u before h), meta dict."""

    states: np.ndarray
    actions: np.ndarray
    meta: dict[str, Any]


def initial_states(plant: Plant, rng: np.random.Generator, n: int,
                   widen: float) -> np.ndarray:
    """(n, D) uniform in the initial-state box widened by ``widen`` about its centre."""
    centre = 0.5 * (plant.initial_state_low + plant.initial_state_high)
    half = 0.5 * (plant.initial_state_high - plant.initial_state_low) * widen
    return rng.uniform(centre - half, centre + half, size=(n, plant.state_dim))


def random_actions(plant: Plant, rng: np.random.Generator, n: int, n_steps: int,
                   config: CollectConfig) -> np.ndarray:
    """(n, T, D') random controls inside the limits (distribution: module docstring)."""
    du = plant.control_dim
    amp = rng.uniform(config.min_amplitude, 1.0, size=(n, 1, 1))
    iid = rng.uniform(-1.0, 1.0, size=(n, n_steps, du))
    innov = rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), size=(n, n_steps, du))
    ar = np.empty((n, n_steps, du))
    a = rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), size=(n, du))
    rho, gain = config.ar_rho, math.sqrt(1.0 - config.ar_rho**2)
    for t in range(n_steps):
        a = rho * a + gain * innov[:, t]
        ar[:, t] = a
    ar = np.clip(0.5 * ar, -1.0, 1.0)
    use_iid = rng.random(size=(n, 1, 1)) < config.iid_fraction
    e = amp * np.where(use_iid, iid, ar)
    if config.corner_fraction > 0.0:  # drawn after the default ones: corner_fraction 0 draws nothing more
        box = rng.uniform(-1.0, 1.0, size=(n, n_steps, du))
        e = np.where(rng.random(size=(n, 1, 1)) < config.corner_fraction, box, e)
    uh, lo, hi = plant.holding_control, plant.control_low, plant.control_high
    u = np.where(e >= 0.0, uh + e * (hi - uh), uh + e * (uh - lo))
    return np.clip(u, lo, hi)


def _first_exit(x: np.ndarray, target: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """(n,) int: the first step (0..T) at which each rollout x (n, T+1, D) is non-finite or
    beyond ``bound``; T+1 for a rollout that never leaves."""
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(x).all(axis=2) & np.all(np.abs(x - target) <= bound, axis=2))
    any_bad = bad.any(axis=1)
    return np.where(any_bad, bad.argmax(axis=1), x.shape[1])


def _what_would_work(plant: Plant, config: CollectConfig, exits: np.ndarray,
                     n_finite: int) -> str:
    """Settings under which ``config`` would succeed, each checked against the exit steps
    seen: a shorter ``--steps`` only where enough rollouts survived that long (with the
    ``wncs train --horizon`` it then needs, when shorter than the quick training preset's
    horizon), ``--preset paper`` only where enough rollouts stayed finite. Fewer
    ``--trajectories`` is never offered: the try cap scales with them, so a survival rate
    below 1 / ``max_attempts_factor`` fails at every count."""
    from wncs_apps.training.presets import preset as train_preset

    want, cap = config.n_trajectories, config.max_attempts_factor * config.n_trajectories
    need = min(1.0, 1.5 * want / cap)  # survival rate that reaches N with a margin
    horizon = train_preset("quick", plant.name).horizon  # wncs train's default needs T >= this
    options = []
    horizons = [t for t in range(1, config.n_steps) if np.mean(exits > t) >= need]
    if horizons:
        t = horizons[-1]
        train = "" if t >= horizon else f", then wncs train --horizon {t} (the quick preset's {horizon} needs " \
                                        f"{horizon} steps)"
        options.append(f"--steps {t} (about {np.mean(exits > t):.0%} survive that long{train})")
    if math.isfinite(config.divergence_factor) and n_finite >= need * exits.size:
        options.append("--preset paper (keeps every finite rollout)")
    return ", or ".join(options) if options else (
        "declare a smaller initial_state box or a wider divergence_bound for the plant "
        f"(fewer --trajectories cannot help: {config.max_attempts_factor} tries per trajectory "
        f"need more than 1 in {config.max_attempts_factor} to survive)")


def collect_with_config(plant: Plant, config: CollectConfig,
                        progress: bool = True) -> Dataset:
    """Collect exactly ``config.n_trajectories`` surviving rollouts, or raise.

    Rollouts are judged in the order they are drawn; ``attempted`` counts those judged
    (up to the one that completes N; the rest of that last batch is simulated but never
    judged), so ``n_trajectories + dropped == attempted`` always. After every batch, if
    even an optimistic survival rate ((survivors + 3) / judged, a rule-of-three upper
    bound) cannot reach N within ``max_attempts_factor * N`` tries, collection stops at
    once (after the first batch: seconds) instead of drawing the rest.

    Raises:
        DatasetError: N cannot be reached under the drop rule; the message says what
            would work (fewer steps, with the training horizon they need, or the paper preset).
    """
    from wncs_mj.progress import progress as tqdm

    rng = np.random.default_rng(config.seed)
    bound = plant.divergence_bound * config.divergence_factor
    want, cap = config.n_trajectories, config.max_attempts_factor * config.n_trajectories
    kept_x: list[np.ndarray] = []
    kept_u: list[np.ndarray] = []
    exits: list[np.ndarray] = []
    kept = attempted = nonfinite = beyond = survivors = 0
    bar = tqdm(total=want, desc=f"collect {plant.name}", unit="traj", disable=not progress,
               fine=True)
    try:
        while kept < want and attempted < cap:
            # Draw what is still needed, scaled up by the survival rate seen so far.
            need = want - kept
            if attempted:
                rate = max((attempted - nonfinite - beyond) / attempted,
                           1.0 / config.max_attempts_factor)
                need = math.ceil(1.1 * need / rate)
            n = min(config.batch_size, cap - attempted, need)
            x0 = initial_states(plant, rng, n, config.state_widen)
            u = random_actions(plant, rng, n, config.n_steps, config)
            x = plant.rollout(x0, u)
            finite = np.all(np.isfinite(x), axis=(1, 2))
            with np.errstate(invalid="ignore"):
                inside = np.all(np.abs(x - plant.target_state) <= bound, axis=(1, 2))
            ok = finite & inside
            ok_idx = np.flatnonzero(ok)
            take = ok_idx[: want - kept]
            # Judge rollouts in order up to the one completing N (all of them otherwise).
            judged = int(take[-1]) + 1 if take.size == want - kept else n
            attempted += judged
            survivors += int(ok[:judged].sum())
            nonfinite += int((~finite[:judged]).sum())
            beyond += int((finite & ~inside)[:judged].sum())
            exits.append(_first_exit(x[:judged], plant.target_state, bound))
            if take.size:
                kept_x.append(x[take])
                kept_u.append(u[take])
                kept += take.size
                bar.update(take.size)
            bar.set_postfix(dropped=nonfinite + beyond)
            optimistic = min(1.0, (survivors + 3) / attempted)
            if kept < want and kept + optimistic * (cap - attempted) < want:
                break
    finally:
        bar.close()
    if kept < want:
        seen = np.concatenate(exits)
        raise DatasetError(
            f"{plant.name}: {survivors} of {attempted} rollouts of {config.n_steps} steps "
            f"stayed within {config.divergence_factor} x the divergence bound, so "
            f"{want} trajectories cannot be had within {cap} tries "
            f"(max_attempts_factor {config.max_attempts_factor} x {want}); would work: "
            f"{_what_would_work(plant, config, seen, attempted - nonfinite)}")
    meta = {
        "plant": plant.name,
        "plant_file": plant.xml_path.name,
        "plant_sha256": plant.file_sha256,
        "plant_mjcf_sha256": plant.mjcf_sha256,
        "plant_spec": plant.spec,
        "plant_spec_sha256": plant.spec_sha256,
        "plant_spec_file": str(plant.spec_path) if plant.spec_path else None,
        "plant_provenance": dict(plant.provenance),
        "target_state": plant.target_state.tolist(),
        "dt": plant.control_period_s,
        "transmission": plant.transmission.name,
        "state_names": list(plant.state_names),
        "control_names": list(plant.control_names),
        "seed": config.seed,
        "n_trajectories": kept,
        "n_steps": config.n_steps,
        "requested": want,
        "attempted": attempted,
        "dropped": nonfinite + beyond,
        "dropped_nonfinite": nonfinite,
        "dropped_beyond_bound": beyond,
        "divergence_bound": (bound.tolist() if np.all(np.isfinite(bound)) else None),
        "initial_state_low": (0.5 * (plant.initial_state_low + plant.initial_state_high)
                              - 0.5 * config.state_widen
                              * (plant.initial_state_high - plant.initial_state_low)).tolist(),
        "initial_state_high": (0.5 * (plant.initial_state_low + plant.initial_state_high)
                               + 0.5 * config.state_widen
                               * (plant.initial_state_high - plant.initial_state_low)).tolist(),
        "action_distribution": (
            f"per trajectory amplitude U({config.min_amplitude}, 1); noise i.i.d. U(-1, 1) "
            f"(share {config.iid_fraction}) or AR(1) rho={config.ar_rho} (0.5 x unit "
            f"variance, clipped to [-1, 1]); mapped about the holding control "
            f"{plant.holding_control.tolist()} to the limits "
            f"[{plant.control_low.tolist()}, {plant.control_high.tolist()}]"
            + (f"; share {config.corner_fraction} of the trajectories instead i.i.d. uniform "
               f"over the whole box [-1, 1]^D' (amplitude 1, corners included)"
               if config.corner_fraction > 0.0 else "")),
        "config": {k: (None if isinstance(v, float) and math.isinf(v) else v)
                   for k, v in dataclasses.asdict(config).items()},
        # the bytes depend on it for the cubic transmission (u**3): wncs_mj.numerics
        "float64_ufunc_kind": float64_ufunc_kind(),
    }
    states = np.concatenate(kept_x)
    actions = np.concatenate(kept_u)
    return Dataset(states=states, actions=actions, meta=meta)


def collect(plant: Plant, n_trajectories: int, n_steps: int, seed: int,
            progress: bool = True, **options: Any) -> Dataset:
    """Collect a dataset (the ``quick`` defaults for everything not given).

    Args:
        plant: the plant.
        n_trajectories, n_steps: N and T.
        seed: seed of the one generator.
        progress: show a tqdm bar.
        **options: other :class:`CollectConfig` fields (e.g. ``divergence_factor``).
    """
    config = CollectConfig(n_trajectories=n_trajectories, n_steps=n_steps, seed=seed, **options)
    return collect_with_config(plant, config, progress=progress)


def _check_out_path(path: Path) -> None:
    check_output_path("--out", path, suffix=".npz", create_parents=False)


def collect_bytes(config: CollectConfig, plant: Plant) -> int:
    """Peak bytes of a collection: the kept trajectories, their concatenation and the
    .npz buffer written from it (3 copies of the dataset) plus one batch's rollout and
    action-drawing arrays."""
    d, du = plant.state_dim, plant.control_dim
    batch = min(config.batch_size, config.n_trajectories)
    return (3 * dataset_bytes(config.n_trajectories, config.n_steps, d, du)
            + 8 * batch * ((config.n_steps + 1) * d + 6 * config.n_steps * du))


def save_dataset(path: str | os.PathLike[str], dataset: Dataset) -> None:
    """Write ``dataset`` to ``path`` (.npz) atomically (temp file beside it, then replace)."""
    path = Path(path)
    _check_out_path(path)
    buf = io.BytesIO()
    np.savez(buf, states=dataset.states, actions=dataset.actions, meta=np.array(json.dumps(dataset.meta)))
    atomic_write_bytes(path, buf.getvalue())


def load_dataset(path: str | os.PathLike[str], plant: Plant | None = None) -> Dataset:
    """Read a dataset written by :func:`save_dataset`.

    Raises:
        DatasetError: missing or corrupt file, wrong keys/shapes/dtypes, or (with
            ``plant``) collected on another plant file (sha256 differs) or dimensions.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset {str(path)!r} does not exist: accepted an .npz written "
                           f"by wncs collect")
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            missing = {"states", "actions", "meta"} - keys
            if missing:
                raise DatasetError(f"dataset {str(path)!r} lacks {sorted(missing)}: accepted an "
                                   f".npz with states, actions and meta")
            states, actions, meta_raw = z["states"], z["actions"], z["meta"]
    except DatasetError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"dataset {str(path)!r} is not a readable .npz ({exc}): accepted an "
                           f".npz written by wncs collect") from None
    try:
        meta = json.loads(str(meta_raw))
        if not isinstance(meta, dict):
            raise ValueError("not an object")
    except ValueError as exc:
        raise DatasetError(f"dataset {str(path)!r}: meta is not a JSON object ({exc})") from None
    if states.dtype != np.float64 or actions.dtype != np.float64:
        raise DatasetError(f"dataset {str(path)!r}: dtypes {states.dtype}/{actions.dtype}: "
                           f"accepted float64")
    if states.ndim != 3 or actions.ndim != 3 or states.shape[0] != actions.shape[0] \
            or states.shape[1] != actions.shape[1] + 1:
        raise DatasetError(f"dataset {str(path)!r}: states {states.shape} and actions "
                           f"{actions.shape}: accepted (N, T+1, D) and (N, T, D')")
    if plant is not None:
        if meta.get("plant_sha256") != plant.file_sha256:
            from wncs_mj.plants.spec import identity_difference

            what = identity_difference(meta, plant) if meta.get("plant") == plant.name else ""
            raise DatasetError(
                f"dataset {str(path)!r} was collected on {meta.get('plant')!r} "
                f"(sha256 {str(meta.get('plant_sha256'))[:12]}), not on {plant.name!r} "
                f"(sha256 {plant.file_sha256[:12]})" + (f": differs in {what}" if what else "")
                + ": accepted data of this plant file")
        if states.shape[2] != plant.state_dim or actions.shape[2] != plant.control_dim:
            raise DatasetError(f"dataset {str(path)!r}: dimensions {states.shape[2]}/"
                               f"{actions.shape[2]}: accepted {plant.state_dim}/"
                               f"{plant.control_dim} for {plant.name!r}")
    return Dataset(states=states, actions=actions, meta=meta)


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", required=True,
                        help="registered plant name or path to an MJCF file")
    parser.add_argument("--plant-spec", default=None, metavar="SPEC.json",
                        help="side-car spec for the plant (default: FILE.wncs.json beside it)")
    parser.add_argument("--out", required=True, help="output FILE.npz")
    parser.add_argument("--preset", default="quick", choices=list(PRESETS),
                        help="sizes and drop rule (default quick: 4000 x 25 steps)")
    parser.add_argument("--trajectories", type=int, default=None,
                        help="trajectories N to keep (overrides the preset)")
    parser.add_argument("--steps", type=int, default=None,
                        help="control steps T per trajectory (overrides the preset)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--corner-fraction", type=float, default=None,
                        help="share of trajectories with i.i.d. actions uniform over the whole "
                             "input box, corners included (default 0: the axis-heavy draws only)")
    parser.add_argument("--threads", type=int, default=None,
                        help="rollout threads (default: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    config = preset(args.preset, n_trajectories=args.trajectories, n_steps=args.steps,
                    seed=args.seed, corner_fraction=args.corner_fraction)
    if args.threads is not None:
        check_int("--threads", args.threads, 1)
    _check_out_path(out)
    check_plant_spec("--plant", args.plant)
    plant = load_plant(args.plant, nthread=args.threads, spec=args.plant_spec)
    check_fits_in_memory(f"--trajectories {config.n_trajectories} x --steps {config.n_steps} "
                         f"(the dataset while collecting and saving)", collect_bytes(config, plant))
    dataset = collect_with_config(plant, config, progress=not args.no_progress)
    save_dataset(out, dataset)
    m = dataset.meta
    print(f"{plant.name}: kept {m['n_trajectories']} of {m['attempted']} rollouts x "
          f"{m['n_steps']} steps (dropped {m['dropped']}: {m['dropped_nonfinite']} non-finite, "
          f"{m['dropped_beyond_bound']} beyond the bound) -> {out}")
    return 0
