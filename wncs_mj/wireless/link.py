"""The links: what happens to a packet, and who may send on a shared channel.

Plain numbers in (powers, gains, delays, windows), vectorised over n simulations; this
module imports nothing above :mod:`wncs_mj.wireless`. Two parts:

**One link per loop** (:class:`ScLink` sensor -> controller, :class:`CaLink`
controller -> actuator). Rules, per control step t:

- Fading: a packet sent at t survives iff p |h_t|^2 >= gamma0 N0 W L (the reference
  power), |h_t|^2 freshly drawn each step (:func:`fading_ok`). ``perfect`` links skip
  fading: every packet survives.
- Perfect comms (SC): the scheduler is not consulted: a_t = Gamma_t = 1 and the battery
  pays min(p_SC, p_b) (it floors at 0 and never blocks delivery); no transmission is
  error-forced (:meth:`ScLink.admit`).
- Forced CA failures: on the window's steps no command packet survives, whatever the
  fading (with ``perfect`` too: then the window is the only CA failure).
- Collisions (shared channel): a packet lost to the medium access (``lost``) is sent
  (the battery paid) but never arrives.
- Delays: each link's delay d_t of the packet it would send at t is pre-drawn; a link
  without delays runs the zero-delay rule (everything within step t) bit for bit.

  SC: a state sampled and sent at s (sent, fading ok) arrives at s + d_s. At an arrival
  step tau the newest sample wins; a packet whose sample is not newer than the newest
  already received is stale: discarded and counted (with those that lost to a newer
  arrival in the same step). The reset state counts as a sample of step -1, so the
  packet of step 0 is fresh. ``delivered`` is "a fresh sample arrived at tau", its
  ``age`` tau - s (the sensor's AoI becomes age + 1).

  CA: each command packet carries its creation step t' and arrives at t' + d if it
  survives fading (drawn at t') and was not sent in the forced-failure window; a packet
  with d >= N_c could not be used (every entry it holds is past) and is dropped. The
  actuator chooses what to apply from the arriving packet
  (:meth:`wncs_mj.wireless.ActuatorCache.apply_delayed`).

  In-flight packets sit in :class:`PacketRing` buffers with one slot per arrival step,
  sized by the largest pre-drawn delay (CA: capped at N_c - 1); no Python loop over
  simulations per step.

**Medium access of K loops sharing C sub-channels** (:class:`MediumAccess`, registry
:data:`MEDIUM_ACCESS`). Each step it takes the loops' requests (:class:`AccessRequests`,
(N, K) arrays) and returns who sent, whose packet collided and who deferred
(:class:`AccessOutcome`); each loop's :class:`ScLink` then fades what was sent and not
lost. Collisions cost the sender's battery and do not reset the AoI; deferred loops pay
nothing and their AoI keeps counting.

- ``scheduled``: a central joint scheduler (:mod:`wncs_mj.wireless.joint_scheduler`)
  grants at most C loops a step, collision-free.
- ``tdma``: fixed slots: sub-channel j of step t belongs to loop (t C + j) mod K, which
  sends there whenever it runs and its battery can pay.
- ``slotted-aloha``: each loop decides alone, by its own single-loop Lyapunov decision,
  and picks one of the C sub-channels uniformly; two or more senders on one sub-channel
  all collide.
- ``csma``: each loop decides alone as in ALOHA, picks a sub-channel uniformly and
  draws a back-off uniformly from W mini-slots; per sub-channel the earliest sends,
  senders tied at the earliest mini-slot collide, the rest hear the channel busy and
  defer (they decide again next step).

Randomness: the draws of loop k in simulation i (sub-channel, back-off, the ``random``
scheduler's keys) come from its own stream, ``SeedSequence(seed, spawn_key=(KEY, k, i))``
(:func:`draw_access`), so adding a loop changes no other loop's draws, and every MAC of a
comparison sees the same draws.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar, NamedTuple

import numpy as np

from wncs_mj.errors import ConfigError
from wncs_mj.plugins import MEDIUM_ACCESS as MEDIUM_ACCESS_REGISTRY
from wncs_mj.validation import check_choice, check_int
from wncs_mj.wireless.joint_scheduler import (SCHEDULERS, JointDecision, JointSchedulerConfig,
                                              build_joint_scheduler)

__all__ = ["ACCESS_KEY", "AccessDraws", "AccessOutcome", "AccessRequests", "CaLink", "CaOutcome",
           "DEFAULT_BACKOFF_WINDOW", "MEDIUM_ACCESS", "MediumAccess", "MediumAccessConfig", "PacketRing",
           "RANDOM_ACCESS", "SCHEDULER_KEY", "BUILTIN_MEDIUM_ACCESS", "builtin_medium_access", "ScAdmission", "ScLink", "ScOutcome", "StepColumns",
           "build_medium_access",
           "channel_utilisation", "check_delays",
           "draw_access", "fading_ok", "link_constant", "unique_earliest_probability"]

SCHEDULER_KEY: int = 2**31 - 3
"""Spawn-key prefix of the ``random`` scheduler's per-(loop, simulation) streams."""

ACCESS_KEY: int = 2**31 - 4
"""Spawn-key prefix of the random-access MACs' per-(loop, simulation) streams."""

DEFAULT_BACKOFF_WINDOW: int = 8
"""W, the mini-slots a CSMA back-off is drawn from (``--backoff-window``)."""


def fading_ok(power_w: float | np.ndarray, gain: np.ndarray,
              reference_power_w: float | np.ndarray) -> np.ndarray:
    """bool, p |h|^2 >= gamma0 N0 W L: the packet survives the fading (``gain`` = |h|^2;
    the powers scalars or broadcast against it)."""
    return power_w * gain >= reference_power_w


def link_constant(name: str, value: float | np.ndarray, n: int) -> float | np.ndarray:
    """A link's power or reference power: one float for every simulation, or one per
    simulation ((n,) float64: evaluations stacked into one batch with different SNR, path
    loss, outage or K-factor, :func:`wncs_mj.loop.closed_loop.run_stacked`)."""
    if np.ndim(value) == 0:
        return float(value)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise ConfigError(f"{name} has shape {arr.shape}; accepted a number or ({n},) values (W)")
    return arr


def _rows(value: float | np.ndarray) -> float | np.ndarray:
    """A link constant shaped to broadcast against (n, k) simulation-major gains."""
    return value if np.ndim(value) == 0 else np.asarray(value)[:, None]


def check_delays(name: str, delays: np.ndarray | None, n: int, steps: int) -> np.ndarray | None:
    """``delays`` as an (n, T) int64 array of values >= 0 (None stays None)."""
    if delays is None:
        return None
    arr = np.asarray(delays)
    if arr.shape != (n, steps) or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 0):
        raise ConfigError(f"{name} has shape {arr.shape} dtype {arr.dtype}; accepted: ({n}, {steps}) "
                          "integers >= 0 (steps), or None for no delay")
    return arr.astype(np.int64)


class StepColumns:
    """Step t's column ``f(values[:, t])`` of an (n, T, ...) array, read in order.

    A column of the simulation-major array is n rows scattered a whole row of T steps
    apart (at n = 1000 one such read costs more than the arithmetic on it); this keeps
    ``f`` of a block of ``chunk`` steps in step-major order, made by one copy per block,
    and hands out its rows. ``f`` is elementwise (each entry's value is what it gives
    on that entry alone), so every column holds the bits ``f(values[:, t])`` holds.
    """

    def __init__(self, values: np.ndarray, f: Callable[[np.ndarray], np.ndarray] | None = None,
                 chunk: int = 64) -> None:
        self.values, self.f, self.chunk = values, f, int(chunk)
        self._start = 0
        self._block: np.ndarray | None = None

    def __getitem__(self, t: int) -> np.ndarray:
        """(n, ...) step t's column (a view of the block: read it, do not write it)."""
        k = t - self._start
        if self._block is None or not 0 <= k < self._block.shape[0]:
            block = np.ascontiguousarray(np.moveaxis(self.values[:, t:t + self.chunk], 1, 0))
            self._block = block if self.f is None else self.f(block)
            self._start, k = t, 0
        return self._block[k]


class PacketRing:
    """In-flight packets of one link, n simulations x ``slots`` arrival slots: the packet
    arriving at step tau sits in slot tau % slots (slots = the largest delay + 1, so the
    pending arrivals t .. t + slots - 1 never share one); a later packet for the same
    slot replaces the earlier (it is newer)."""

    def __init__(self, n: int, slots: int, shape: tuple[int, ...]) -> None:
        self.slots = slots
        self.time = np.full((n, slots), -1, dtype=np.int64)  # the packet's send step; -1 empty
        self.data = np.zeros((n, slots) + shape)

    def put(self, send: np.ndarray, slot: np.ndarray, data: np.ndarray, t: int) -> None:
        """Rows where ``send`` (n,) bool put ``data`` (n, ...) sent at t into ``slot`` (n,)."""
        rows = np.flatnonzero(send)
        self.time[rows, slot[rows]] = t
        self.data[rows, slot[rows]] = data[rows]

    def take(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """Empty ``slot``: ((n,) send steps, -1 where nothing arrives; (n, ...) the data)."""
        time, data = self.time[:, slot].copy(), self.data[:, slot].copy()
        self.time[:, slot] = -1
        return time, data


class ScAdmission(NamedTuple):
    """What the SC link sends at step t, each (n,): a (bool), gamma (Gamma_t), error_forced
    (bool), energy_j (the battery's cost of one transmission, J; one float64 for all n
    unless under ``perfect``, where it is min(p_SC, p_b) per simulation)."""

    a: np.ndarray
    gamma: np.ndarray
    error_forced: np.ndarray
    energy_j: np.ndarray | np.float64


class ScOutcome(NamedTuple):
    """The SC link's step t, each (n,).

    delivered: a (fresh) state reached the controller. age: None without delays, else
    int tau - s of the delivered sample (0 where none). sample: (n, D) the delivered
    state (rows where delivered). stale: None without delays, else the arrivals
    discarded as stale. sent_delay: the delay of the packet sent at t that survived the
    link (0 without delays), -1 where none.
    """

    delivered: np.ndarray
    age: np.ndarray | None
    sample: np.ndarray
    stale: np.ndarray | None
    sent_delay: np.ndarray


class ScLink:
    """The sensor -> controller links of n simulations (module doc, rules).

    Args:
        power_w: p_SC (W), also the battery energy of one transmission (J); a number, or
            (n,) one per simulation (:func:`link_constant`).
        reference_power_w: gamma0 N0 W L (W), as ``power_w``.
        gain: (n, T) fading power gains |h|^2.
        delay: (n, T) int >= 0 or None (no delay).
        perfect: every packet survives, and the scheduler is not consulted.
        state_dim: D, the size of a state packet.
    """

    def __init__(self, power_w: float | np.ndarray, reference_power_w: float | np.ndarray, gain: np.ndarray,
                 delay: np.ndarray | None, perfect: bool, state_dim: int) -> None:
        n, T = gain.shape
        self.power_w = link_constant("sc_power_w", power_w, n)
        self.reference_power_w = link_constant("reference_power_w", reference_power_w, n)
        self.gain, self.perfect = gain, perfect
        self.delay = check_delays("sc_delay", delay, n, T)
        self._faded_ok = StepColumns(gain, lambda g: fading_ok(self.power_w, g, self.reference_power_w))
        if self.delay is not None:
            self._delay_at = StepColumns(self.delay)
            self.ring = PacketRing(n, int(self.delay.max(initial=0)) + 1, (state_dim,))
            self._superseded = np.zeros((n, self.ring.slots), dtype=np.int64)
            self._newest = np.full(n, -1, dtype=np.int64)  # the reset state: sample of step -1

    @property
    def slots(self) -> int:
        """Arrival slots in flight (1 without delays)."""
        return 1 if self.delay is None else self.ring.slots

    def admit(self, a: np.ndarray | None, gamma: np.ndarray | None, error_forced: np.ndarray | None,
              ran: np.ndarray, battery_j: np.ndarray, label: str) -> ScAdmission:
        """The scheduler's decisions (each (n,), entries of simulations not run ignored),
        or under ``perfect`` none (all three None): a = Gamma = 1 and the battery pays
        min(p_SC, p_b)."""
        n = ran.shape[0]
        if self.perfect:
            return ScAdmission(np.ones(n, dtype=bool), np.ones(n), np.zeros(n, dtype=bool),
                               np.minimum(self.power_w, battery_j))
        if a is None or gamma is None or error_forced is None:
            raise ConfigError(f"{label}: end_step needs a, gamma and error_forced unless perfect_comms")
        return ScAdmission(a & ran, np.where(ran, gamma, 0.0), error_forced & ran,
                           np.float64(self.power_w) if np.ndim(self.power_w) == 0 else self.power_w)

    def transmit(self, t: int, a: np.ndarray, x: np.ndarray, ran: np.ndarray,
                 lost: np.ndarray | None = None) -> ScOutcome:
        """Send x_t (n, D) where ``a`` (n,) bool, except where ``lost`` (collided); fade;
        deliver what arrives now (module doc)."""
        survived = a if self.perfect else a & self._faded_ok[t]
        if lost is not None:
            survived = survived & ~lost
        if self.delay is None:
            return ScOutcome(survived, None, x, None, np.where(survived & ran, 0, -1))
        sent = survived & ran
        delay = self._delay_at[t]
        sent_delay = np.where(sent, delay, -1)
        ring, now = self.ring, t % self.ring.slots
        slot = (t + delay) % ring.slots
        # a packet already in the slot arrives with this newer one and loses to it
        rows = np.flatnonzero(sent)
        self._superseded[rows, slot[rows]] += ring.time[rows, slot[rows]] >= 0
        ring.put(sent, slot, x, t)
        s_time, sample = ring.take(now)
        fresh = (s_time >= 0) & (s_time > self._newest)
        stale = self._superseded[:, now] + ((s_time >= 0) & ~fresh)
        self._superseded[:, now] = 0
        self._newest = np.where(fresh, s_time, self._newest)
        return ScOutcome(fresh & ran, np.where(fresh, t - s_time, 0), sample, np.where(ran, stale, 0), sent_delay)


class CaOutcome(NamedTuple):
    """The CA link's step t, each (n,): arrived (a command packet arrives now), created
    (its creation step t'), plan ((n, N_c, D') its actions), sent_delay (the delay of the
    packet sent at t that survived, 0 without delays; -1 where none)."""

    arrived: np.ndarray
    created: np.ndarray
    plan: np.ndarray
    sent_delay: np.ndarray


class CaLink:
    """The controller -> actuator links of n simulations (module doc, rules).

    Args:
        power_w: p_CA (W). reference_power_w: gamma0 N0 W L (W). Each a number or (n,)
            one per simulation (:func:`link_constant`).
        gain: (n, T) fading power gains. delay: (n, T) int >= 0 or None.
        perfect: no fading (the forced window still fails).
        forced_failures: (start, count): every packet sent on steps start ..
            start + count - 1 fails; each an int, or (n,) ints per simulation.
        nc: N_c, actions per packet. control_dim: D'.
    """

    def __init__(self, power_w: float | np.ndarray, reference_power_w: float | np.ndarray, gain: np.ndarray,
                 delay: np.ndarray | None, perfect: bool, forced_failures: tuple[int, int], nc: int,
                 control_dim: int) -> None:
        n, T = gain.shape
        self.power_w = link_constant("ca_power_w", power_w, n)
        self.reference_power_w = link_constant("reference_power_w", reference_power_w, n)
        self.gain, self.perfect = gain, perfect
        self.nc = int(nc)
        start, count = forced_failures
        if np.ndim(start) == 0 and np.ndim(count) == 0:
            self.forced = np.zeros(T, dtype=bool)  # (T,): one window for every simulation
            if count > 0:
                self.forced[int(start):int(start) + int(count)] = True
        else:  # (n, T): a window per simulation (stacked evaluations)
            first = np.broadcast_to(np.asarray(start, dtype=np.int64), (n,))
            steps = np.arange(T)[None, :]
            self.forced = (steps >= first[:, None]) & (steps < (first + np.asarray(count, dtype=np.int64))[:, None])
        self.delay = check_delays("ca_delay", delay, n, T)
        self._faded_ok = StepColumns(gain, lambda g: fading_ok(self.power_w, g, self.reference_power_w))
        if self.delay is not None:
            self._delay_at = StepColumns(self.delay)
            lag = min(int(self.delay.max(initial=0)), self.nc - 1)
            self.ring = PacketRing(n, lag + 1, (self.nc, control_dim))

    def arrivals(self, start: int = 0, stop: int | None = None) -> np.ndarray | None:
        """(n, stop - start) bool: the packet sent at step t (start <= t < stop, default
        every step) arrives at once (what :meth:`transmit` finds: fading and the forced
        window, both drawn before the run); None where the link has delays (a packet may
        arrive later, out of order)."""
        if self.delay is not None:
            return None
        gain = self.gain[:, start:stop]
        ok = ~np.broadcast_to(self.forced[..., start:stop], gain.shape)
        return ok if self.perfect else ok & fading_ok(_rows(self.power_w), gain, _rows(self.reference_power_w))

    def transmit(self, t: int, plan: np.ndarray, ran: np.ndarray) -> CaOutcome:
        """Send ``plan`` (n, N_c, D') created at t; return the packet arriving now."""
        n = plan.shape[0]
        forced = self.forced[..., t]  # one bool, or (n,) per simulation
        if self.perfect:
            ok = ~np.broadcast_to(forced, (n,))
        else:
            ok = self._faded_ok[t] & ~forced
        if self.delay is None:
            return CaOutcome(ok, np.full(n, t, dtype=np.int64), plan, np.where(ok & ran, 0, -1))
        d = self._delay_at[t]
        ok = ok & (d < self.nc)  # a packet N_c or more steps late is useless
        self.ring.put(ok, (t + d) % self.ring.slots, plan, t)
        created, plan_in = self.ring.take(t % self.ring.slots)
        return CaOutcome(created >= 0, created, plan_in, np.where(ok & ran, d, -1))


# ----------------------------------------------------------------------------------------
# Medium access


MEDIUM_ACCESS: tuple[str, ...] = ("scheduled", "tdma", "slotted-aloha", "csma")
"""The medium-access schemes (module doc); ``scheduled`` is the default."""


@dataclass(frozen=True)
class MediumAccessConfig:
    """Which medium access, the channel and the decision weights.

    Attributes:
        name: one of :data:`MEDIUM_ACCESS`.
        channels: C >= 1 sub-channels (packets per step).
        scheduler: the joint scheduler of ``scheduled`` (one of
            :data:`wncs_mj.wireless.joint_scheduler.SCHEDULERS`); the others decide
            without one (``lyapunov`` recorded).
        V, delta: the drift-plus-penalty weights of every Lyapunov decision.
        backoff_window: W >= 1 mini-slots of a CSMA back-off.
    """

    name: str = "scheduled"
    channels: int = 1
    scheduler: str = "lyapunov"
    V: float = 10.0
    delta: float = 0.3
    backoff_window: int = DEFAULT_BACKOFF_WINDOW

    def __post_init__(self) -> None:
        MEDIUM_ACCESS_REGISTRY.entry(self.name, "mac")  # a built-in or a registered plug-in
        check_int("channels", self.channels, 1)
        check_choice("scheduler", self.scheduler, SCHEDULERS)
        check_int("backoff_window", self.backoff_window, 1)
        if self.name != "scheduled" and self.scheduler != "lyapunov":
            raise ConfigError(f"scheduler={self.scheduler!r} with mac={self.name!r}: a joint scheduler "
                              "only serves mac='scheduled'; accepted 'lyapunov' (the loops' own rule)")

    def scheduler_config(self, name: str, channels: int) -> JointSchedulerConfig:
        """A :class:`JointSchedulerConfig` with this config's V and delta."""
        return JointSchedulerConfig(name=name, channels=channels, V=self.V, delta=self.delta)


class AccessRequests(NamedTuple):
    """The loops' state at step t, each (N, K) (units as in
    :meth:`wncs_mj.wireless.JointScheduler.schedule`): queue, battery_j, aoi_prev,
    error_if_skip, active; sc_power_w and sensing_j scalars (J)."""

    queue: np.ndarray
    battery_j: np.ndarray
    aoi_prev: np.ndarray
    error_if_skip: np.ndarray
    active: np.ndarray
    sc_power_w: float
    sensing_j: float


class AccessDraws(NamedTuple):
    """Pre-drawn randomness of every loop and simulation, each (N, T, K): priority (the
    ``random`` scheduler's keys in [0, 1)), channel_u (uniform [0, 1): the sub-channel is
    floor(u C)), backoff (int in 0 .. W - 1)."""

    priority: np.ndarray
    channel_u: np.ndarray
    backoff: np.ndarray


class AccessOutcome(NamedTuple):
    """One step of the medium access, each (N, K).

    sent: bool, the loop transmitted (its battery pays). gamma: Gamma_t in [sent, 1].
    collided: sent, but lost to another sender on its sub-channel (no delivery).
    deferred: wanted to send, held back (CSMA: the channel was busy); pays nothing.
    error_forced: the transmission was made because the error bound demanded it.
    unserved: the error bound demanded a transmission the battery could pay, none made.
    demand: the loops that would send without the channel's limit (``capacity_bound``
    where its row sum exceeds C).
    """

    sent: np.ndarray
    gamma: np.ndarray
    collided: np.ndarray
    deferred: np.ndarray
    error_forced: np.ndarray
    unserved: np.ndarray
    demand: np.ndarray


def draw_access(config: MediumAccessConfig, seed: int, sims: int, steps: int, loops: int,
                random_access: bool | None = None) -> AccessDraws:
    """Every loop's and simulation's draws (module doc, "Randomness"); only what
    ``config`` uses is drawn (the rest is zeros). ``random_access``: whether the medium
    access draws sub-channels and back-offs (default: the built-in's
    :attr:`MediumAccess.random_access`; a plug-in's attribute of that name)."""
    shape = (sims, steps, loops)
    priority, channel_u = np.zeros(shape), np.zeros(shape)
    backoff = np.zeros(shape, dtype=np.int64)
    if random_access is None:
        random_access = _CLASSES[config.name].random_access if config.name in _CLASSES else False
    if config.name == "scheduled" and build_joint_scheduler(config.scheduler_config(config.scheduler, 1)).needs_priority:
        for k in range(loops):
            for i in range(sims):
                ss = np.random.SeedSequence(seed, spawn_key=(SCHEDULER_KEY, k, i))
                priority[i, :, k] = np.random.default_rng(ss).random(steps)
    if random_access:
        W = config.backoff_window
        for k in range(loops):
            for i in range(sims):
                rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ACCESS_KEY, k, i)))
                channel_u[i, :, k] = rng.random(steps)
                backoff[i, :, k] = rng.integers(0, W, size=steps)
    return AccessDraws(priority, channel_u, backoff)


def _sub_channel_counts(want: np.ndarray, channel: np.ndarray, channels: int) -> np.ndarray:
    """(N, K) int: how many loops of ``want`` chose each loop's sub-channel ``channel``."""
    onehot = want[..., None] & (channel[..., None] == np.arange(channels))  # (N, K, C)
    counts = onehot.sum(axis=1)  # (N, C)
    return np.take_along_axis(counts, channel, axis=1)


class MediumAccess:
    """One step of a medium-access scheme (subclasses: :data:`MEDIUM_ACCESS`)."""

    name: ClassVar[str] = ""
    random_access: ClassVar[bool] = False
    """True where the loops decide alone and contend (draws sub-channels and back-offs)."""
    uses_backoff: ClassVar[bool] = False
    """True where the back-off window W matters (``backoff_window``)."""

    def __init__(self, config: MediumAccessConfig, loops: int) -> None:
        if not isinstance(config, MediumAccessConfig) or config.name != self.name:
            raise ConfigError(f"config={config!r}: expected a MediumAccessConfig named {self.name!r}")
        self.config, self.loops = config, int(loops)
        self.channels = int(config.channels)

    def access(self, req: AccessRequests, t: int, draws: AccessDraws) -> AccessOutcome:
        """Who sends at step t, whose packet collides, who defers (module doc)."""
        raise NotImplementedError  # pragma: no cover


class ScheduledAccess(MediumAccess):
    """A central joint scheduler grants at most C loops, collision-free; ``error_forced``
    by the Lyapunov scheduler solved again without the error bound (E := 0), none for a
    baseline."""

    name = "scheduled"

    def __init__(self, config: MediumAccessConfig, loops: int) -> None:
        super().__init__(config, loops)
        self.scheduler = build_joint_scheduler(config.scheduler_config(config.scheduler, self.channels))
        self.free = self.scheduler if config.scheduler == "lyapunov" else None

    def access(self, req: AccessRequests, t: int, draws: AccessDraws) -> AccessOutcome:
        r = req
        prio = draws.priority[:, t]
        dec = self.scheduler.schedule(r.queue, r.battery_j, r.aoi_prev, r.sc_power_w, r.sensing_j,
                                      r.error_if_skip, r.active, t, prio)
        if self.free is not None:
            free = self.free.schedule(r.queue, r.battery_j, r.aoi_prev, r.sc_power_w, r.sensing_j,
                                      np.zeros_like(r.error_if_skip), r.active, t, prio).a
            forced = dec.a & ~free
        else:
            forced = np.zeros_like(dec.a)
        none = np.zeros_like(dec.a)
        return AccessOutcome(dec.a, dec.gamma, none, none, forced, dec.unserved, dec.demand)


class _DecideAlone(MediumAccess):
    """The loops decide alone (each its single-loop Lyapunov decision: the joint
    Lyapunov scheduler with a capacity that never binds); subclasses resolve the
    contention."""

    def __init__(self, config: MediumAccessConfig, loops: int) -> None:
        super().__init__(config, loops)
        self.own = build_joint_scheduler(config.scheduler_config("lyapunov", max(self.loops, 1)))

    def access(self, req: AccessRequests, t: int, draws: AccessDraws) -> AccessOutcome:
        r = req
        dec, resolve = self.own.schedule_with(r.queue, r.battery_j, r.aoi_prev, r.sc_power_w, r.sensing_j,
                                              r.error_if_skip, r.active, t)
        want = dec.a
        sent, collided = self.contend(want, t, draws)
        final = resolve(sent)
        forced = sent & ~resolve.free_choice
        return AccessOutcome(sent, final.gamma, collided, want & ~sent, forced, final.unserved, dec.demand)

    def contend(self, want: np.ndarray, t: int, draws: AccessDraws) -> tuple[np.ndarray, np.ndarray]:
        """(sent, collided), each (N, K) bool, from the loops that want to send."""
        raise NotImplementedError  # pragma: no cover


class TdmaAccess(MediumAccess):
    """Fixed slots: sub-channel j of step t belongs to loop (t C + j) mod K; the owner
    sends whenever it runs and can pay (every loop if C >= K)."""

    name = "tdma"

    def __init__(self, config: MediumAccessConfig, loops: int) -> None:
        super().__init__(config, loops)
        self.own = build_joint_scheduler(config.scheduler_config("lyapunov", max(self.loops, 1)))

    def slot_owners(self, t: int) -> np.ndarray:
        """(K,) bool, the loops that own a sub-channel of step t."""
        owners = np.zeros(self.loops, dtype=bool)
        owners[(t * self.channels + np.arange(min(self.channels, self.loops))) % self.loops] = True
        return owners

    def access(self, req: AccessRequests, t: int, draws: AccessDraws) -> AccessOutcome:
        r = req
        dec, resolve = self.own.schedule_with(r.queue, r.battery_j, r.aoi_prev, r.sc_power_w, r.sensing_j,
                                              r.error_if_skip, r.active, t)
        sent = self.slot_owners(t)[None, :] & r.active & resolve.affordable
        final = resolve(sent)
        none = np.zeros_like(sent)
        return AccessOutcome(sent, final.gamma, none, none, none, final.unserved, r.active & resolve.affordable)


class SlottedAlohaAccess(_DecideAlone):
    """Each sender picks one of C sub-channels uniformly; two or more on one all collide."""

    name = "slotted-aloha"
    random_access = True

    def contend(self, want: np.ndarray, t: int, draws: AccessDraws) -> tuple[np.ndarray, np.ndarray]:
        channel = np.minimum((draws.channel_u[:, t] * self.channels).astype(np.int64), self.channels - 1)
        collided = want & (_sub_channel_counts(want, channel, self.channels) >= 2)
        return want, collided


class CsmaAccess(_DecideAlone):
    """Each sender picks a sub-channel uniformly and a back-off in W mini-slots; per
    sub-channel the earliest sends, ties at the earliest collide, the rest defer."""

    name = "csma"
    random_access = True
    uses_backoff = True

    def contend(self, want: np.ndarray, t: int, draws: AccessDraws) -> tuple[np.ndarray, np.ndarray]:
        C, W = self.channels, self.config.backoff_window
        channel = np.minimum((draws.channel_u[:, t] * C).astype(np.int64), C - 1)
        backoff = draws.backoff[:, t]
        onehot = want[..., None] & (channel[..., None] == np.arange(C))  # (N, K, C)
        earliest_per = np.where(onehot, backoff[..., None], W).min(axis=1)  # (N, C)
        earliest = want & (backoff == np.take_along_axis(earliest_per, channel, axis=1))
        collided = earliest & (_sub_channel_counts(earliest, channel, C) >= 2)
        return earliest, collided


_CLASSES: dict[str, type[MediumAccess]] = {
    cls.name: cls for cls in (ScheduledAccess, TdmaAccess, SlottedAlohaAccess, CsmaAccess)}
assert tuple(_CLASSES) == MEDIUM_ACCESS

RANDOM_ACCESS: tuple[str, ...] = tuple(n for n, cls in _CLASSES.items() if cls.random_access)
"""The medium accesses whose loops decide alone and contend (no central knowledge)."""

BACKOFF_ACCESS: tuple[str, ...] = tuple(n for n, cls in _CLASSES.items() if cls.uses_backoff)
"""The built-in medium accesses the back-off window acts on (``--backoff-window``)."""


BUILTIN_MEDIUM_ACCESS: tuple[str, ...] = MEDIUM_ACCESS
"""The shipped medium accesses, registered below in :data:`wncs_mj.plugins.MEDIUM_ACCESS` (:func:`builtin_medium_access`)."""


def build_medium_access(config: MediumAccessConfig, loops: int) -> MediumAccess:
    """The built-in medium access ``config.name`` names, for K = ``loops`` loops."""
    if not isinstance(config, MediumAccessConfig):
        raise ConfigError(f"config={config!r} is not a MediumAccessConfig")
    check_int("loops", loops, 1)
    if config.name not in _CLASSES:
        raise ConfigError(f"mac={config.name!r} is not built in: build a plug-in through "
                          "wncs_mj.plugins.MEDIUM_ACCESS")
    return _CLASSES[config.name](config, loops)


def builtin_medium_access(plant: object, config: object, *, name: str, loops: int,
                          access_config: MediumAccessConfig) -> MediumAccess:
    """Factory of the shipped medium accesses (the plug-in contract: ``factory(plant,
    config, loops=K, access_config=...)`` returns an object with ``access(requests, t,
    draws) -> AccessOutcome`` and a ``random_access`` flag)."""
    return build_medium_access(access_config, loops)


for _name in BUILTIN_MEDIUM_ACCESS:
    MEDIUM_ACCESS_REGISTRY.register(_name, builtin_medium_access, builtin=True)


def channel_utilisation(sent: np.ndarray, collided: np.ndarray | None, channels: int) -> float:
    """Packets sent without collision / (C N T) of (N, T, K) bool arrays: the share of
    the channel's sub-channel-steps that carried a packet (<= 1 under every MAC)."""
    n, T, _ = sent.shape
    ok = sent if collided is None else sent & ~collided
    return float(ok.sum()) / float(channels * n * T)


def unique_earliest_probability(contenders: int, window: int) -> float:
    """P(the smallest of n i.i.d. uniform draws from W mini-slots is unique):
    sum_{m=1}^{W} n (1/W) ((W - m)/W)^(n - 1) (minimum in slot m, counting from the
    first; the other n - 1 draw later). 1 for n = 1, 0 for n = 0."""
    check_int("contenders", contenders, 0)
    check_int("window", window, 1)
    n, W = contenders, window
    if n == 0:
        return 0.0
    return float(sum(n / W * ((W - m) / W) ** (n - 1) for m in range(1, W + 1)))
