"""Executors for independent closed-loop runs: ``local`` (in this process) and ``ray``.

The unit of work is a block: one evaluation point (an :class:`EvaluationConfig`), one
method and simulations [a, b) of its ``sims``. A block draws exactly the randomness the
whole run draws for those simulations (``SeedSequence(seed).spawn(sims)[a:b]``,
:func:`wncs_mj.loop.prepare_evaluation` ``sim_range``) and
:func:`wncs_mj.loop.merge_results` joins the blocks of a (point, method), recomputing
every population metric from the merged per-simulation arrays.

The block decomposition is a function of the configuration and ``block_sims`` only,
never of the number of workers, and both executors run the same blocks: ``local`` and
``ray`` give the same bits for the same seed. (A learned controller's float32 network
gives bits that depend on the batch size: measured, a 132 -> 1 linear layer changes its
per-row output for most row counts. So splitting a run into smaller blocks changes the
learned controllers' last bits, which is why ``block_sims`` is part of the evaluation's
identity; with numpy-only controllers such as the oracle, the merged blocks equal the
single-block run bit for bit.) The default ``block_sims=None`` runs one block per
(point, method): today's numbers, with the points and methods spread over the workers.

Ray is optional (``pip install -e '.[ray]'``): tasks (``ray.remote``) on a local Ray
started with ``workers`` CPUs, or on an existing cluster (``address``). The driver
keeps the progress bar (simulations finished, across workers) and writes every cache
file; workers write nothing.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, EvaluationResult, prepare_evaluation, run_evaluation
from wncs_mj.validation import check_choice, check_int

EXECUTORS: tuple[str, ...] = ("local", "ray")
"""Accepted by ``--executor``."""

RAY_INSTALL = "pip install -e '.[ray]'"
REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Block:
    """One unit of work: ``method`` of ``config`` on simulations [start, stop)."""

    config: EvaluationConfig
    method: str
    start: int
    stop: int

    @property
    def sims(self) -> int:
        """Simulations in the block."""
        return self.stop - self.start


def split_blocks(config: EvaluationConfig, block_sims: int | None = None) -> list[Block]:
    """Blocks of ``config``: per method (in order), simulations in runs of ``block_sims``
    (the last one shorter; None: one block of all ``config.sims``)."""
    if block_sims is not None:
        check_int("block_sims", block_sims, 1)
    size = config.sims if block_sims is None else min(block_sims, config.sims)
    return [Block(config, m, a, min(a + size, config.sims))
            for m in config.methods for a in range(0, config.sims, size)]


@dataclass(frozen=True)
class ScenarioBlock:
    """One shared-channel scenario (:class:`wncs_mj.loop.multi_loop.MultiLoopConfig`), run
    whole: its loops are coupled at every step, so it is not split by simulations.
    Its result is :meth:`wncs_mj.loop.multi_loop.MultiLoopResult.summary` (plain data)."""

    config: Any

    @property
    def sims(self) -> int:
        """Loop-simulations in the scenario (K N), for progress counts."""
        return int(self.config.evaluation.sims * self.config.n_loops)

    @property
    def steps(self) -> int:
        """Control steps T."""
        return int(self.config.evaluation.steps)


_PLANTS: dict[str, Any] = {}
"""Plants loaded by this process's blocks (a worker runs many blocks of few plants)."""

_CONTROLLERS: dict[Any, Any] = {}
"""Controllers built by this process's scenario blocks
(:func:`wncs_mj.loop.multi_loop.controller_key`)."""


def run_block(block: Block | ScenarioBlock) -> Any:
    """Run one block here (a worker's task; also the local executor's).

    Returns the block's :class:`EvaluationResult` (one method, ``block.sims`` rows), or
    for a :class:`ScenarioBlock` the scenario's summary dict.
    """
    from wncs_mj.plants import load_plant

    if isinstance(block, ScenarioBlock):
        from wncs_mj.loop.multi_loop import prepare_multi_loop, run_multi_loop

        setup = prepare_multi_loop(block.config, plants=_PLANTS, controllers=_CONTROLLERS)
        return run_multi_loop(setup, progress=False).summary()

    cfg = dataclasses.replace(block.config, methods=(block.method,))
    plant = _PLANTS.get(cfg.plant)
    if plant is None:
        plant = _PLANTS[cfg.plant] = load_plant(cfg.plant)
    setup = prepare_evaluation(cfg, plant=plant, sim_range=(block.start, block.stop))
    return run_evaluation(setup, progress=False)


OnDone = Callable[[int, Block], None]
OnResult = Callable[[int, Block, Any], None]
"""``on_result(i, block, result)``: called with each block's result as it lands (the
driver stores it there, so an interrupted run keeps its finished blocks)."""


class LocalExecutor:
    """Runs blocks one after the other in this process."""

    name = "local"
    workers = 1

    def run(self, blocks: Sequence[Block], on_done: OnDone | None = None,
            on_result: OnResult | None = None) -> list[EvaluationResult]:
        """Results of ``blocks``, in order; ``on_result(i, block, result)`` then
        ``on_done(i, block)`` after each."""
        out = []
        for i, b in enumerate(blocks):
            out.append(run_block(b))
            if on_result is not None:
                on_result(i, b, out[-1])
            if on_done is not None:
                on_done(i, b)
        return out

    def close(self) -> None:
        """Nothing to release."""


class RayExecutor:
    """Runs blocks as Ray tasks (one CPU each, torch single-threaded in the loop).

    Args:
        address: an existing cluster's address (``ray.init(address=...)``); None starts
            Ray here with ``workers`` CPUs (default: this machine's).
        workers: CPUs of a locally started Ray.

    Raises:
        ConfigError: Ray is not installed (names the install command).
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError(f"--executor ray: Ray is not installed; install it with {RAY_INSTALL}") from None
        if workers is not None:
            check_int("workers", workers, 1)
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            env = {"PYTHONPATH": os.pathsep.join(p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH", "")) if p),
                   "MUJOCO_GL": os.environ.get("MUJOCO_GL", "disable"), "OMP_NUM_THREADS": "1",
                   "MKL_NUM_THREADS": "1"}
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "runtime_env": {"env_vars": env}}
            if address is not None:
                kw["address"] = address
            elif workers is not None:
                kw["num_cpus"] = workers
            ray.init(**kw)
            self._started = True
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._task = ray.remote(num_cpus=1)(run_block)

    def run(self, blocks: Sequence[Block], on_done: OnDone | None = None,
            on_result: OnResult | None = None) -> list[EvaluationResult]:
        """Results of ``blocks``, in order; ``on_result(i, block, result)`` then
        ``on_done(i, block)`` as each finishes."""
        ray = self._ray
        refs = [self._task.remote(b) for b in blocks]
        index = {r: i for i, r in enumerate(refs)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                got = ray.get(r)  # raise a worker's error here
                if on_result is not None:
                    on_result(index[r], blocks[index[r]], got)
                if on_done is not None:
                    on_done(index[r], blocks[index[r]])
        return list(ray.get(refs))

    def close(self) -> None:
        """Shut down a Ray this executor started (not a cluster it joined)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False


Executor = LocalExecutor | RayExecutor


def make_executor(name: str = "local", address: str | None = None,
                  workers: int | None = None) -> Executor:
    """The executor ``--executor name`` (``--address`` only with ray)."""
    check_choice("--executor", name, EXECUTORS)
    if name == "local":
        if address is not None:
            raise ConfigError(f"--address {address!r}: only with --executor ray")
        return LocalExecutor()
    return RayExecutor(address, workers)


def add_executor_arguments(parser: Any) -> None:
    """``--executor``, ``--address``, ``--workers``, ``--block-sims`` (reproduce, sweep)."""
    parser.add_argument("--executor", default="local", metavar="local|ray",
                        help="where closed-loop runs execute: local (default, this process) or ray "
                             f"(Ray tasks; needs {RAY_INSTALL})")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="join this Ray cluster (e.g. auto or ray://host:10001); default: start Ray here")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="CPUs of a Ray started here (default: all)")
    parser.add_argument("--block-sims", type=int, default=None, metavar="B",
                        help="split each (point, method) into blocks of B simulations (default: one "
                             "block; part of the results' identity, the same under every executor)")
