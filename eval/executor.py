"""Executors for independent closed-loop runs: ``local`` (in this process) and ``ray``.

The unit of work is a block: one evaluation point (an :class:`EvaluationConfig`), one
method and simulations [a, b) of its ``sims``. A block draws exactly the randomness the
whole run draws for those simulations (``SeedSequence(seed).spawn(sims)[a:b]``,
:func:`wncs_mj.loop.prepare_evaluation` ``sim_range``) and
:func:`wncs_mj.loop.merge_results` joins the blocks of a (point, method), recomputing
every population metric from the merged per-simulation arrays.

The block decomposition is a function of the configuration and ``block_sims`` only,
never of the number of workers, and both executors run the same blocks: ``local`` and
``ray`` give the same bits for the same seed. (``block_sims`` stays part of the
evaluation's identity: a block of fewer than ``MIN_BATCH_ROWS`` simulations is padded, but
torch's kernels may round a row by batch size on other machines than the one measured.)
The default ``block_sims=None`` runs one block per (point, method).

Stacked batches: blocks that differ only in the randomness, the links, the scheduler's
weights and the CA failure window (:data:`wncs_mj.loop.closed_loop.STACKABLE_SETTINGS`), of
one method and controller, run as one batch (:func:`plan_stacks`, :func:`run_stack`: one
loop over all their simulations, the per-step Python work paid once), at most
:data:`STACK_SIMS` simulations each and cut further so that every worker gets work. A
simulation's bits do not depend on the batch it runs in (the networks evaluate at least
``MIN_BATCH_ROWS`` rows and run a one-output layer as two, the error model sums in a fixed
order; tests check stacked against alone), so the batches change no result and are no part
of any cache key; the block files stay per block.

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

import numpy as np

from wncs_mj import REPO_ROOT
from wncs_mj.errors import ConfigError
from wncs_mj.loop import EvaluationConfig, EvaluationResult, prepare_evaluation, run_evaluation
from wncs_mj.validation import check_choice, check_finite, check_int

EXECUTORS: tuple[str, ...] = ("auto", "local", "ray")
"""Accepted by ``--executor``. ``auto`` (``wncs reproduce``'s default): Ray on every CPU of
this machine where Ray is installed, the machine has two or more and the work is not
small (the ``tiny`` preset runs here), else this process; a Ray that fails to start is
said in one line and the runs go on in this process (:func:`make_executor`)."""

RAY_INSTALL = "pip install -e '.[ray]'"
CONNECT_TIMEOUT_S = 30.0
"""Default ``--connect-timeout``: seconds to reach a Ray cluster before giving up."""
ADDRESS_FORMS = "auto, HOST:PORT (a cluster's GCS, e.g. 10.0.0.5:6379) or ray://HOST:PORT (Ray Client)"
"""The ``--address`` forms accepted."""


@dataclass(frozen=True)
class Block:
    """One unit of work: ``method`` of ``config`` on simulations [start, stop)."""

    config: EvaluationConfig
    method: str
    start: int
    stop: int
    error_model: Any = None
    """A reference method's (the oracle's) fitted prediction-error model, fitted once for
    every block of its setting (:func:`fit_reference_error_model`); None: the block's
    controller fits its own."""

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

_LOOP_CONTROLLERS: dict[Any, Any] = {}
"""Controllers built by this process's single-loop blocks (:func:`block_controller`)."""


def block_controller(cfg: EvaluationConfig, plant: Any, method: str, error_model: Any = None) -> Any:
    """The controller of a block's (settings, method): built once per
    :func:`wncs_mj.loop.loop_controller_key` and state of the checkpoint's files (name,
    size, modification time) in this process, and reused by every later block with that
    key. A controller is reset at the start of each run, so a reused one runs the bits a
    fresh one does (a test checks); a sweep's points that differ only in the links, the
    box or the scheduler then share one model load, LQR design and (the oracle's)
    error-model fit. ``error_model``: the oracle's, already fitted (:attr:`Block.error_model`)."""
    from wncs_mj.control.registry import checkpoint_dir, learned
    from wncs_mj.loop import build_loop_controller, loop_controller_key, resolve_checkpoints

    stamp: tuple[Any, ...] = ()
    if learned((method,)):
        folder = checkpoint_dir(resolve_checkpoints(cfg, plant.name), method)
        try:
            stats = [(f.name, f.stat()) for f in sorted(folder.iterdir()) if f.is_file()]
            stamp = tuple((name, st.st_size, st.st_mtime_ns) for name, st in stats)
        except OSError:  # missing: building it raises the error that names it
            return build_loop_controller(cfg, plant, method)
    key = (loop_controller_key(cfg, plant.name, method), stamp)
    if key not in _LOOP_CONTROLLERS:
        _LOOP_CONTROLLERS[key] = build_loop_controller(cfg, plant, method, error_model=error_model)
    return _LOOP_CONTROLLERS[key]


def fit_reference_error_model(cfg: EvaluationConfig, method: str) -> Any:
    """The prediction-error model a reference method's (the oracle's) controller fits for
    ``cfg``: one executor task, so that the blocks of one setting spread over several
    workers share one fit instead of each worker fitting it (the same bits: the same
    build, :func:`wncs_mj.loop.build_loop_controller`)."""
    from wncs_mj.loop import build_loop_controller
    from wncs_mj.plugins import load_plugins

    load_plugins(cfg.plugins)
    return build_loop_controller(cfg, _plant(cfg.plant), method).error_model


def _plant(spec: str) -> Any:
    """The plant ``spec`` names, loaded once per process (:data:`_PLANTS`)."""
    from wncs_mj.plants import load_plant

    if spec not in _PLANTS:
        _PLANTS[spec] = load_plant(spec)
    return _PLANTS[spec]


def run_block(block: Block | ScenarioBlock) -> Any:
    """Run one block here (a worker's task; also the local executor's).

    Returns the block's :class:`EvaluationResult` (one method, ``block.sims`` rows), or
    for a :class:`ScenarioBlock` the scenario's summary dict.

    The config's plug-ins (``EvaluationConfig.plugins``) are imported first, so that a Ray
    worker knows the names they register (a config arrives unpickled, not re-validated).
    """
    from wncs_mj.plugins import load_plugins

    load_plugins((block.config.evaluation if isinstance(block, ScenarioBlock) else block.config).plugins)
    if isinstance(block, ScenarioBlock):
        from wncs_mj.loop.multi_loop import prepare_multi_loop, run_multi_loop

        setup = prepare_multi_loop(block.config, plants=_PLANTS, controllers=_CONTROLLERS)
        return run_multi_loop(setup, progress=False).summary()

    cfg = dataclasses.replace(block.config, methods=(block.method,))
    plant = _plant(cfg.plant)
    ctrl = block_controller(cfg, plant, block.method, block.error_model)
    setup = prepare_evaluation(cfg, plant=plant, sim_range=(block.start, block.stop), controllers={block.method: ctrl})
    return run_evaluation(setup, progress=False)


def run_stack(blocks: Sequence[Block]) -> list[EvaluationResult]:
    """Run blocks that stack (:func:`stack_key`) as one batch here (a worker's task; also
    the local executor's): :func:`wncs_mj.loop.closed_loop.run_stacked` on one controller,
    built for the first block (the blocks share its key). Returns each block's
    :class:`EvaluationResult`, in order, bit for bit what :func:`run_block` gives it."""
    from wncs_mj.loop.closed_loop import run_stacked
    from wncs_mj.plugins import load_plugins

    if len(blocks) == 1:
        return [run_block(blocks[0])]
    first = blocks[0]
    load_plugins(first.config.plugins)
    plant = _plant(first.config.plant)
    ctrl = block_controller(dataclasses.replace(first.config, methods=(first.method,)), plant, first.method,
                            first.error_model)
    setups = [prepare_evaluation(dataclasses.replace(b.config, methods=(b.method,)), plant=plant,
                                 sim_range=(b.start, b.stop), controllers={b.method: ctrl}) for b in blocks]
    return run_stacked(setups)


STACK_SIMS: int = 1000
"""At most this many simulations per stacked batch (:func:`plan_stacks`; a larger block
runs alone): a batch's trace is about 0.6 kB per simulation-step, so 1000 simulations x
1000 steps hold about 0.6 GB per worker."""


def stack_key(block: Block | ScenarioBlock) -> Any:
    """The key under which blocks run as one batch (:func:`run_stack`), None for a block
    that runs alone: a shared-channel scenario, a block of a split run (``--block-sims``),
    or a plug-in controller or sensor policy (they may read any setting). Blocks stack
    when they share the method, the controller
    (:func:`wncs_mj.loop.loop_controller_key`; a learned controller reads no seed, the
    oracle's error-model fit does) and every setting but
    :data:`wncs_mj.loop.closed_loop.STACKABLE_SETTINGS`."""
    from wncs_mj.control.registry import METHODS, learned
    from wncs_mj.loop import loop_controller_key
    from wncs_mj.loop.closed_loop import stack_signature
    from wncs_mj.plugins import SENSOR_POLICIES

    if not isinstance(block, Block) or block.method not in METHODS:
        return None
    if block.start != 0 or block.stop != block.config.sims:  # --block-sims: its size is the unit of work asked for
        return None
    cfg = dataclasses.replace(block.config, methods=(block.method,))
    if cfg.plugins or cfg.sensor_policy not in SENSOR_POLICIES.builtin_names():
        return None
    controller = loop_controller_key(dataclasses.replace(cfg, seed=0) if learned((block.method,)) else cfg,
                                     cfg.plant, block.method)
    return (block.method, controller, stack_signature(cfg), id(block.error_model))


def plan_stacks(blocks: Sequence[Block | ScenarioBlock], stack_sims: int = STACK_SIMS,
                tasks: int = 1) -> list[list[int]]:
    """Indices of ``blocks`` in batches: the blocks of one :func:`stack_key` in order of
    appearance, cut into consecutive runs of at most ``stack_sims`` simulations, and cut
    further (by simulations, evenly) while there are fewer than ``tasks`` batches and a
    batch holds more than one block, so that W workers get at least W tasks. A block
    with no key is a batch of its own. The batches change no bits (:func:`run_stack`),
    only how the work is shared."""
    check_int("stack_sims", stack_sims, 1)
    groups: dict[Any, list[int]] = {}
    out: list[list[int]] = []
    for i, b in enumerate(blocks):
        k = stack_key(b)
        if k is None:
            out.append([i])
        else:
            groups.setdefault(k, []).append(i)
    for idx in groups.values():
        batch: list[int] = []
        rows = 0
        for i in idx:
            n = blocks[i].sims
            if batch and rows + n > stack_sims:
                out.append(batch)
                batch, rows = [], 0
            batch.append(i)
            rows += n
        if batch:
            out.append(batch)
    while out and len(out) < tasks:
        j = max(range(len(out)), key=lambda k: (len(out[k]) > 1, sum(blocks[i].sims for i in out[k])))
        if len(out[j]) < 2:
            break
        batch = out.pop(j)
        sims = np.cumsum([blocks[i].sims for i in batch])
        cut = int(np.clip(np.searchsorted(sims, sims[-1] / 2.0), 0, len(batch) - 2)) + 1
        out[j:j] = [batch[:cut], batch[cut:]]
    return sorted(out, key=lambda b: b[0])


def block_size(block: Block | ScenarioBlock) -> int:
    """Simulation-steps of a block (loop-simulation-steps of a scenario): its work, roughly."""
    steps = block.steps if isinstance(block, ScenarioBlock) else block.config.steps
    return int(block.sims) * int(steps)


OnDone = Callable[[int, Block], None]
OnResult = Callable[[int, Block, Any], None]
"""``on_result(i, block, result)``: called with each block's result as it lands (the
driver stores it there, so an interrupted run keeps its finished blocks)."""


def _deliver(batch: list[int], results: list[Any], blocks: Sequence[Any], out: list[Any],
             on_result: OnResult | None, on_done: OnDone | None) -> None:
    """A finished batch's results (one per block, in ``batch`` order) into ``out``, each
    followed by ``on_result(i, block, result)`` and ``on_done(i, block)``."""
    for i, result in zip(batch, results):
        out[i] = result
        if on_result is not None:
            on_result(i, blocks[i], result)
        if on_done is not None:
            on_done(i, blocks[i])


class LocalExecutor:
    """Runs blocks one batch after the other in this process (:func:`plan_stacks`)."""

    name = "local"
    workers = 1

    def __init__(self, stack_sims: int = STACK_SIMS) -> None:
        check_int("stack_sims", stack_sims, 1)
        self.stack_sims = int(stack_sims)

    def run(self, blocks: Sequence[Block], on_done: OnDone | None = None,
            on_result: OnResult | None = None) -> list[EvaluationResult]:
        """Results of ``blocks``, in order; ``on_result(i, block, result)`` then
        ``on_done(i, block)`` for each block as its batch finishes."""
        out: list[Any] = [None] * len(blocks)
        for batch in plan_stacks(blocks, self.stack_sims):
            _deliver(batch, run_stack([blocks[i] for i in batch]), blocks, out, on_result, on_done)
        return out

    def map(self, function: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``[function(*args) for args in calls]``, here."""
        return [function(*args) for args in calls]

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

    def __init__(self, address: str | None = None, workers: int | None = None,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S, stack_sims: int = STACK_SIMS) -> None:
        check_int("stack_sims", stack_sims, 1)
        self.stack_sims = int(stack_sims)
        form = parse_address(address) if address is not None else None
        check_finite("--connect-timeout", connect_timeout_s, low=0.0, low_open=True)
        try:
            import ray
        except ImportError:
            raise ConfigError(f"--executor ray: Ray is not installed; install it with {RAY_INSTALL}") from None
        if workers is not None:
            check_int("workers", workers, 1)
        if form is not None:
            probe_address(address, form, connect_timeout_s)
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
            _bounded_init(ray, kw, address, connect_timeout_s)
            self._started = True
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._task = ray.remote(num_cpus=1)(run_stack)  # a batch of one runs run_block
        self._remote: dict[Callable[..., Any], Any] = {}  # map's tasks, one per function

    def run(self, blocks: Sequence[Block], on_done: OnDone | None = None,
            on_result: OnResult | None = None) -> list[EvaluationResult]:
        """Results of ``blocks``, in order; ``on_result(i, block, result)`` then
        ``on_done(i, block)`` as each finishes."""
        ray = self._ray
        sent = self._with_reference_fits(blocks)
        # batches of stacked blocks, at least two per worker where the blocks allow it
        batches = plan_stacks(sent, self.stack_sims, tasks=2 * self.workers)
        # the largest first (simulation-steps), so that the last to finish is a small one
        # and no worker idles long at the end; the results are the same in any order
        order = sorted(range(len(batches)), key=lambda j: -sum(block_size(blocks[i]) for i in batches[j]))
        submitted = {j: self._task.remote([sent[i] for i in batches[j]]) for j in order}
        index = {submitted[j]: j for j in order}
        out: list[Any] = [None] * len(blocks)
        pending = [submitted[j] for j in order]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:  # ray.get raises a worker's error here
                _deliver(batches[index[r]], ray.get(r), blocks, out, on_result, on_done)
        return out

    def _with_reference_fits(self, blocks: Sequence[Any]) -> list[Any]:
        """``blocks`` with the reference methods' error models fitted first, one task per
        setting (:func:`fit_reference_error_model`): every worker that runs a block of a
        setting would otherwise fit it again (here each oracle fit took about 1 s)."""
        from wncs_mj.control.registry import learned
        from wncs_mj.loop import loop_controller_key

        def key(b: Any) -> Any:  # the setting a block's reference controller is built for; None: none
            if isinstance(b, Block) and b.error_model is None and not learned((b.method,)):
                return loop_controller_key(b.config, b.config.plant, b.method)
            return None

        keyed = [(key(b), b) for b in blocks]
        todo = {k: (b.config, b.method) for k, b in keyed if k is not None}
        if not todo:
            return list(blocks)
        fits = dict(zip(todo, self.map(fit_reference_error_model, list(todo.values()))))
        return [b if k is None else dataclasses.replace(b, error_model=fits[k]) for k, b in keyed]

    def map(self, function: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``[function(*args) for args in calls]``, one Ray task (one CPU) per call, in order
        (``function`` must be importable by the workers: a module-level function)."""
        remote = self._remote.get(function)
        if remote is None:
            remote = self._remote[function] = self._ray.remote(num_cpus=1)(function)
        return list(self._ray.get([remote.remote(*args) for args in calls]))

    def close(self) -> None:
        """Shut down a Ray this executor started (not a cluster it joined)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False


Executor = LocalExecutor | RayExecutor


def parse_address(address: str) -> tuple[str, str, int]:
    """(form, host, port) of an ``--address``: form ``auto`` (host "", port 0), ``gcs``
    (HOST:PORT) or ``client`` (ray://HOST:PORT).

    Raises:
        ConfigError: any other form, or a port outside 1..65535 (names the accepted forms).
    """
    import re

    if address == "auto":
        return "auto", "", 0
    m = re.fullmatch(r"(ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})", address or "")
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise ConfigError(f"--address {address!r}: accepted are {ADDRESS_FORMS}")
    return ("client" if m.group(1) else "gcs"), m.group(2).strip("[]"), int(m.group(3))


def probe_address(address: str, form: tuple[str, str, int], timeout_s: float) -> None:
    """Refuse, in one line, an address no process answers at within ``timeout_s`` (a TCP
    connect, before Ray retries on its own), and ``ray://`` without the Ray Client."""
    import socket

    kind, host, port = form
    if kind == "client":
        try:
            import grpc  # noqa: F401  (what Ray Client needs beyond ray)
        except ImportError:
            raise ConfigError(f"--address {address!r}: Ray Client needs ray[client]; install it with "
                              f"{RAY_INSTALL} (it pulls ray[client]), or give the cluster's HOST:PORT") from None
    if kind == "auto":
        return
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        why = (f"within {timeout_s:g} s (timed out)" if isinstance(exc, TimeoutError)
               else f"({exc.strerror or type(exc).__name__})")  # refused at once: no wait to name
        raise ConfigError(f"--address {address!r}: no Ray cluster answered {why}; "
                          f"start one there (ray start --head), raise --connect-timeout, or drop "
                          f"--address to start Ray on this machine") from None


def _bounded_init(ray: Any, kw: dict[str, Any], address: str | None, timeout_s: float) -> None:
    """``ray.init(**kw)``, joining ``address`` within ``timeout_s`` (SIGTERM stops the
    wait too), every failure one ConfigError naming the address and the way out.

    Joining a cluster runs in a daemon thread that this one waits on: where an address
    takes the TCP connection and never answers, Ray's GCS client blocks inside C (no
    Python signal handler runs there, and Ray's retry loop catches ``Exception``), so only
    a wait outside it is bounded. A timed-out join is left blocked in its thread; the
    process ends with it. A Ray started here (no ``address``) takes what it takes."""
    where = f"--address {address!r}" if address is not None else "--executor ray (a Ray started here)"
    joined = True
    try:
        if address is None:
            ray.init(**kw)
        else:
            joined = _init_within(ray, kw, timeout_s)
    except (ConnectionError, RuntimeError, ValueError, OSError) as exc:
        _shutdown_quietly(ray)
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        way = ("start one with ray start --head, or drop --address to start Ray on this machine"
               if address == "auto" else "check the address and the cluster, or drop --address to start "
               "Ray on this machine" if address is not None else "see Ray's logs under /tmp/ray")
        raise ConfigError(f"{where}: Ray could not connect ({type(exc).__name__}: {first[:200]}); {way}") from None
    if not joined:
        raise ConfigError(f"{where}: Ray did not connect within {timeout_s:g} s; check the cluster is up "
                          "(ray status there), raise --connect-timeout, or drop --address to start Ray "
                          "on this machine")


def _init_within(ray: Any, kw: dict[str, Any], timeout_s: float) -> bool:
    """Run ``ray.init(**kw)`` in a daemon thread and wait for it at most ``timeout_s``:
    True when it returned, False when it is still running (its exception re-raised here;
    SIGTERM during the wait raises KeyboardInterrupt in the main thread)."""
    import signal
    import threading

    done = threading.Event()
    failed: list[BaseException] = []

    def join() -> None:
        try:
            ray.init(**kw)
        except BaseException as exc:  # noqa: BLE001  (handed to the waiting thread)
            failed.append(exc)
        finally:
            done.set()

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt()

    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, stop) if main else None
    try:
        threading.Thread(target=join, name="ray-init", daemon=True).start()
        if not done.wait(timeout_s):
            return False
    finally:
        if main:
            signal.signal(signal.SIGTERM, old)
    if failed:
        raise failed[0]
    return True


def _shutdown_quietly(ray: Any) -> None:
    """Undo a half-finished ray.init (nothing to undo is fine)."""
    try:
        ray.shutdown()
    except Exception:  # noqa: BLE001  (best effort after a failed start)
        pass


def make_executor(name: str = "local", address: str | None = None,
                  workers: int | None = None, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                  small: bool = False) -> Executor:
    """The executor ``--executor name`` (``--address`` only with ray or auto, which it
    makes ray; a Ray that does not connect within ``connect_timeout_s`` is refused in one
    line). ``auto``: :data:`EXECUTORS`; ``small``: the work is too small to pay for
    starting Ray (auto runs it here)."""
    check_choice("--executor", name, EXECUTORS)
    if name == "auto":
        if address is not None:
            return RayExecutor(address, workers, connect_timeout_s)
        return _auto_executor(workers, connect_timeout_s, small)
    if name == "local":
        if address is not None:
            raise ConfigError(f"--address {address!r}: only with --executor ray")
        return LocalExecutor()
    return RayExecutor(address, workers, connect_timeout_s)


def _auto_executor(workers: int | None, connect_timeout_s: float, small: bool) -> Executor:
    """``--executor auto`` without an address (:data:`EXECUTORS`)."""
    import importlib.util

    cpus = workers if workers is not None else (os.cpu_count() or 1)
    if small or cpus < 2 or importlib.util.find_spec("ray") is None:
        return LocalExecutor()
    try:
        return RayExecutor(None, workers, connect_timeout_s)
    except ConfigError as exc:
        import sys

        print(f"--executor auto: Ray did not start ({exc}); running in this process", file=sys.stderr)
        return LocalExecutor()


def add_executor_arguments(parser: Any, default: str = "local") -> None:
    """``--executor``, ``--address``, ``--workers``, ``--block-sims`` (reproduce, sweep)."""
    parser.add_argument("--executor", default=default, metavar="|".join(EXECUTORS),
                        help="where closed-loop runs execute: local (this process), ray (Ray tasks; "
                             f"needs {RAY_INSTALL}) or auto (Ray on every CPU where it is installed and "
                             f"the machine has two or more, else this process); default {default}")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help=f"join this Ray cluster: {ADDRESS_FORMS}; default: start Ray here")
    parser.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                        help=f"seconds to reach Ray before giving up in one line (default {CONNECT_TIMEOUT_S:g})")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="CPUs of a Ray started here (default: all)")
    parser.add_argument("--block-sims", type=int, default=None, metavar="B",
                        help="split each (point, method) into blocks of B simulations (default: one "
                             "block; part of the results' identity, the same under every executor)")
