"""Your own methods in the loop: one registry per extension kind, open to users.

Four kinds of part plug into the closed loop by name, each behind one registry that the
built-ins go through too (so the built-ins prove the contract):

=================  ==============================================  ==================================
kind               contract (documented where it is defined)       built-ins
=================  ==============================================  ==================================
sensor policy      ``decide(view) -> bool (N,)``                   ``lyapunov`` (the paper's)
                   (:mod:`wncs_mj.wireless.sensor_policy`)
controller         :class:`wncs_mj.control.Controller`             ``proposed``, ``dkac``,
                   (checked when a setup is prepared)              ``dkuc``, ``oracle``
channel            ``draw_gains(rng, steps)``, optionally          ``rician``, ``gilbert-elliott``,
                   ``gain_quantile(p)``                            ``trace``
                   (:mod:`wncs_mj.wireless.channel`)
medium access      ``access(requests, t, draws)``                  ``scheduled``, ``tdma``,
                   (:mod:`wncs_mj.wireless.link`)                  ``slotted-aloha``, ``csma``
=================  ==============================================  ==================================

Registering (like gymnasium's ``register``)::

    from wncs_mj.plugins import register_sensor_policy

    def make(plant, config):              # keyword arguments it does not take are not passed
        return MyPolicy(threshold=8)

    register_sensor_policy("aoi-threshold", make)

Each factory is called as ``factory(plant, config, **keywords)``, with only the keywords
its signature takes (or all of them where it takes ``**kwargs``): ``plant`` the
:class:`wncs_mj.plants.Plant` (a medium access gets loop 0's), ``config`` the
:class:`wncs_mj.loop.EvaluationConfig` (a medium access: the
:class:`wncs_mj.loop.multi_loop.MultiLoopConfig`), and per kind:

- every kind: ``name`` (the registered name), ``options`` (dict: the run's
  ``plugin_options`` of this kind, ``--plugin-option KIND.KEY=VALUE``);
- controller: ``rng`` (its construction generator, same seed -> same controller),
  ``error_model`` (a reference controller's error model fitted earlier, or None);
- medium access: ``loops`` (K), ``access_config``
  (:class:`wncs_mj.wireless.link.MediumAccessConfig`).

Finding plug-ins (like pytest's): a module that registers names is imported by
``--plugin MODULE_OR_FILE`` (``EvaluationConfig.plugins``; :func:`load_plugins`), in the
driver and in every Ray worker before a block runs; a pip-installed package declares
package entry points in the groups of :data:`ENTRY_POINT_GROUPS` (the entry point names the
plug-in and loads its factory), found with no flag.

Identity: every output records each plug-in's module, version and the sha256 of its source
file (:func:`plugin_identity`), and the cache keys of ``wncs reproduce`` and ``wncs sweep``
include those of the plug-ins that are not built in, so an edited plug-in never loads a
stale result. A plug-in option naming an existing file (a channel trace) adds that file's
sha256.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from wncs_mj.errors import ConfigError

__all__ = ["CHANNELS", "CONTROLLERS", "ENTRY_POINT_GROUPS", "KINDS", "MEDIUM_ACCESS", "SENSOR_POLICIES",
           "PluginEntry", "Registry", "call_factory", "load_plugins", "loaded_plugins", "parse_plugin_option",
           "plugin_identity", "register_channel", "register_controller", "register_medium_access",
           "register_sensor_policy"]

KINDS: tuple[str, ...] = ("sensor_policy", "controller", "channel", "medium_access")
"""The extension kinds (also the prefixes of ``--plugin-option KIND.KEY=VALUE``)."""

ENTRY_POINT_GROUPS: dict[str, str] = {
    "sensor_policy": "wncs_mj.sensor_policies",
    "controller": "wncs_mj.controllers",
    "channel": "wncs_mj.channels",
    "medium_access": "wncs_mj.medium_access",
}
"""Package entry-point group of each kind: ``[project.entry-points."wncs_mj.channels"]
my-channel = "my_package.module:factory"`` registers ``my-channel``."""

NAME_FORM = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
"""A plug-in name: letters, digits, ``-`` and ``_`` (it appears in ``--loops PLANT:NAME``,
file names and CSV cells)."""

_BUILTIN_PACKAGES = ("wncs_mj", "wncs_apps")


@dataclass(frozen=True)
class PluginEntry:
    """One registered part.

    Attributes:
        kind: one of :data:`KINDS`. name: the registered name. factory: the callable
        that builds it. builtin: shipped with wncs-mj. learned: (controllers) backed by a
        deep-Koopman checkpoint of that name. source: where it came from (``builtin``,
        a module, a file, or ``entry point <group>``).
    """

    kind: str
    name: str
    factory: Callable[..., Any]
    builtin: bool = False
    learned: bool = False
    source: str = ""


class Registry:
    """The registry of one extension kind (:data:`KINDS`): name -> :class:`PluginEntry`.

    Built-ins register themselves when their modules are imported (:data:`BUILTIN_MODULES`,
    on a registry's first use), package entry
    points are read on first use too; names are listed built-ins first, then in
    registration order.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.group = ENTRY_POINT_GROUPS[kind]
        self._entries: dict[str, PluginEntry] = {}
        self._entry_points_read = False

    # -- registering ------------------------------------------------------------------
    def register(self, name: str, factory: Callable[..., Any], *, builtin: bool = False,
                 learned: bool = False, source: str | None = None) -> None:
        """Register ``factory`` under ``name``.

        Registering a name again is accepted only from the same place (the same module
        and qualified name: a plug-in file imported twice), and replaces it.

        Raises:
            ConfigError: a bad name, a factory that is not callable, or a name already
                registered by another plug-in or built in.
        """
        if not isinstance(name, str) or not NAME_FORM.match(name):
            raise ConfigError(f"{self.kind} name {name!r}: accepted are letters, digits, '-' and '_' "
                              "(starting with a letter or digit)")
        if not callable(factory):
            raise ConfigError(f"{self.kind} {name!r}: factory {factory!r} is not callable; accepted a "
                              "callable factory(plant, config, ...)")
        if not builtin:
            _ensure_builtins()
        old = self._entries.get(name)
        if old is not None and _where(old.factory) != _where(factory):
            what = "a built-in" if old.builtin else f"already registered by {old.source or _where(old.factory)}"
            raise ConfigError(f"{self.kind} {name!r} is {what}; accepted: a name not yet registered "
                              f"(registered: {', '.join(self._entries)})")
        self._entries[name] = PluginEntry(self.kind, name, factory, builtin=builtin, learned=learned,
                                          source=source or ("builtin" if builtin else _where(factory)))

    # -- looking up ---------------------------------------------------------------------
    def names(self) -> tuple[str, ...]:
        """Every registered name: built-ins first, then plug-ins in registration order."""
        self._ready()
        return (tuple(n for n, e in self._entries.items() if e.builtin)
                + tuple(n for n, e in self._entries.items() if not e.builtin))

    def builtin_names(self) -> tuple[str, ...]:
        """The built-in names, in order."""
        self._ready()
        return tuple(n for n, e in self._entries.items() if e.builtin)

    def __contains__(self, name: object) -> bool:
        self._ready()
        return name in self._entries

    def entry(self, name: str, field_name: str | None = None) -> PluginEntry:
        """The entry of ``name``.

        Raises:
            ConfigError: an unknown name (the message lists the registered ones and how to
                add one).
        """
        self._ready()
        got = self._entries.get(name) if isinstance(name, str) else None
        if got is None:
            what = field_name or self.kind
            raise ConfigError(f"unknown {what} {name!r}: accepted are {', '.join(self.names())} (or a "
                              f"plug-in's name: --plugin MODULE_OR_FILE registering it, or a package "
                              f"entry point in group {self.group})")
        return got

    def build(self, name: str, plant: Any, config: Any, **keywords: Any) -> Any:
        """``factory(plant, config, **keywords)`` of ``name`` (:func:`call_factory`), with
        ``name`` and this kind's ``options`` (from ``config.plugin_options``) added.

        Raises:
            ConfigError: an unknown name, the factory returned None, or a plug-in's
                factory raised (named in one line, the error chained as its cause).
        """
        entry = self.entry(name)
        keywords.setdefault("name", name)
        keywords.setdefault("options", kind_options(config, self.kind))
        if entry.builtin:
            built = call_factory(entry.factory, plant, config, **keywords)
        else:
            try:
                built = call_factory(entry.factory, plant, config, **keywords)
            except ConfigError:
                raise
            except Exception as exc:  # noqa: BLE001  (a user's factory: name it in one line)
                raise ConfigError(f"{self.kind} {name!r}: its factory {_where(entry.factory)} raised "
                                  f"{type(exc).__name__}: {exc}") from exc
        if built is None:
            raise ConfigError(f"{self.kind} {name!r}: its factory {_where(entry.factory)} returned None; "
                              "accepted: the factory returns the part it builds")
        return built

    def _ready(self) -> None:
        _ensure_builtins()
        if not self._entry_points_read:
            self._entry_points_read = True
            self._read_entry_points()

    def _read_entry_points(self) -> None:
        """Register every package entry point of :attr:`group` (its object is the factory)."""
        from importlib import metadata

        for ep in metadata.entry_points(group=self.group):
            if ep.name in self._entries:
                continue
            try:
                factory = ep.load()
            except Exception as exc:  # noqa: BLE001  (a broken plug-in is named, not a traceback)
                raise ConfigError(f"entry point {ep.name!r} in group {self.group} ({ep.value}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from None
            self.register(ep.name, factory, source=f"entry point {self.group}: {ep.value}")

    def unregister(self, name: str) -> None:
        """Remove a plug-in (tests; a built-in cannot be removed)."""
        entry = self.entry(name)
        if entry.builtin:
            raise ConfigError(f"{self.kind} {name!r} is a built-in: it cannot be removed")
        del self._entries[name]


SENSOR_POLICIES = Registry("sensor_policy")
"""Sensor policies: each loop's send decision (:mod:`wncs_mj.wireless.sensor_policy`)."""
CONTROLLERS = Registry("controller")
"""Controllers (:class:`wncs_mj.control.Controller`), by method name."""
CHANNELS = Registry("channel")
"""Channels: the per-step power gains of the SC and CA links (:mod:`wncs_mj.wireless.channel`)."""
MEDIUM_ACCESS = Registry("medium_access")
"""Medium access of K loops sharing C sub-channels (:mod:`wncs_mj.wireless.link`)."""

REGISTRIES: dict[str, Registry] = {r.kind: r for r in (SENSOR_POLICIES, CONTROLLERS, CHANNELS, MEDIUM_ACCESS)}


def register_sensor_policy(name: str, factory: Callable[..., Any]) -> None:
    """Register a sensor policy: ``factory(plant, config)`` returns an object with
    ``decide(view) -> bool (N,)`` (:mod:`wncs_mj.wireless.sensor_policy`)."""
    SENSOR_POLICIES.register(name, factory)


def register_controller(name: str, factory: Callable[..., Any]) -> None:
    """Register a controller: ``factory(plant, config)`` returns a
    :class:`wncs_mj.control.Controller` (results, JSON, sweep rows and recordings carry
    ``name``)."""
    CONTROLLERS.register(name, factory)


def register_channel(name: str, factory: Callable[..., Any]) -> None:
    """Register a channel: ``factory(plant, config)`` returns an object with
    ``draw_gains(rng, steps) -> (steps,)`` power gains |h|^2 and, for ``power = least``,
    ``gain_quantile(probability)`` (:mod:`wncs_mj.wireless.channel`)."""
    CHANNELS.register(name, factory)


def register_medium_access(name: str, factory: Callable[..., Any]) -> None:
    """Register a medium access: ``factory(plant, config, loops=K)`` returns an object with
    ``access(requests, t, draws) -> AccessOutcome`` (:mod:`wncs_mj.wireless.link`)."""
    MEDIUM_ACCESS.register(name, factory)


def call_factory(factory: Callable[..., Any], plant: Any, config: Any, **keywords: Any) -> Any:
    """``factory(plant, config, **kw)`` with ``kw`` the ``keywords`` its signature accepts
    (all of them where it takes ``**kwargs``; none it does not take)."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin without a signature: pass the two
        return factory(plant, config)
    params = sig.parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return factory(plant, config, **keywords)
    accepted = {p.name for p in params if p.kind in (inspect.Parameter.KEYWORD_ONLY,
                                                     inspect.Parameter.POSITIONAL_OR_KEYWORD)}
    return factory(plant, config, **{k: v for k, v in keywords.items() if k in accepted})


# ---------------------------------------------------------------------------- options


def parse_plugin_option(text: str) -> tuple[str, Any]:
    """``KIND.KEY=VALUE`` -> (``KIND.KEY``, value): VALUE read as JSON where it is JSON (a
    number, true/false, a list), else kept as a string.

    Raises:
        ConfigError: not that form, or KIND not one of :data:`KINDS`.
    """
    key, sep, raw = str(text).partition("=")
    if not sep:
        raise ConfigError(f"--plugin-option {text!r}: expected KIND.KEY=VALUE with KIND one of "
                          f"{', '.join(KINDS)} (e.g. channel.p_good_to_bad=0.05)")
    key = _option_key(key.strip(), f"--plugin-option {text!r}")
    try:
        value: Any = json.loads(raw)
    except ValueError:
        value = raw
    return key, value


def _option_key(key: str, shown: str) -> str:
    """``key`` if it reads ``KIND.KEY`` with KIND one of :data:`KINDS`, else ConfigError
    naming ``shown`` (the flag or entry it came from)."""
    kind, dot, name = key.partition(".")
    if not dot or not name or kind not in KINDS:
        raise ConfigError(f"{shown}: expected KIND.KEY=VALUE with KIND one of {', '.join(KINDS)} "
                          "(e.g. channel.p_good_to_bad=0.05)")
    return key


def canonical_options(value: Any) -> tuple[tuple[str, Any], ...]:
    """``plugin_options`` as sorted (``KIND.KEY``, value) pairs, from a mapping, pairs or
    ``KIND.KEY=VALUE`` strings; values must be JSON (numbers, strings, bools, lists).

    Raises:
        ConfigError: a key not ``KIND.KEY``, or a value JSON cannot hold.
    """
    if value is None:
        return ()
    if isinstance(value, Mapping):
        items = list(value.items())
    else:
        items = []
        for item in value:
            items.append(parse_plugin_option(item) if isinstance(item, str) else tuple(item))
    out: dict[str, Any] = {}
    for item in items:
        if len(item) != 2:
            raise ConfigError(f"plugin_options entry {item!r}: expected (KIND.KEY, value)")
        key, v = item
        key = _option_key(str(key), f"plugin_options key {key!r}")
        try:
            json.dumps(v, allow_nan=False)
        except (TypeError, ValueError):
            raise ConfigError(f"plugin_options {key}={v!r}: accepted JSON values (numbers, strings, "
                              "booleans, lists)") from None
        out[str(key)] = tuple(v) if isinstance(v, list) else v
    return tuple(sorted(out.items()))


def kind_options(config: Any, kind: str) -> dict[str, Any]:
    """The ``plugin_options`` of ``kind`` in ``config`` (an EvaluationConfig or a
    MultiLoopConfig), keys without the ``KIND.`` prefix."""
    ev = getattr(config, "evaluation", config)
    pairs = getattr(ev, "plugin_options", ()) or ()
    prefix = kind + "."
    return {k[len(prefix):]: v for k, v in pairs if k.startswith(prefix)}


# ---------------------------------------------------------------------------- loading


@dataclass
class _Loaded:
    spec: str
    module: str
    path: Path | None
    sha256: str | None


_LOADED: dict[str, _Loaded] = {}


def file_module_name(path: Path) -> str:
    """The module name a plug-in file is imported as: ``wncs_plugin_<stem>_<sha256 of its
    absolute path, 10 hex>``, one per file whatever its content (an edited file is
    imported again under the same name; the driver and the Ray workers agree on it)."""
    stem = re.sub(r"[^0-9A-Za-z_]", "_", path.stem)
    return f"wncs_plugin_{stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:10]}"


def load_plugins(specs: Iterable[str]) -> list[str]:
    """Import every ``MODULE_OR_FILE`` of ``specs``: a path to a ``.py`` file (relative to
    the working directory) or an importable module name. Each is imported once per
    process, except a file whose bytes changed since: it is imported again (its names
    registered anew), so an edited plug-in is never run under its old identity. What they
    register is then accepted by name everywhere. Returns the specs as loaded (files as
    absolute paths, so that Ray workers started elsewhere find them).

    Raises:
        ConfigError: a file that does not exist or is no ``.py``, a module that cannot be
            imported, or an error raised while importing it (named, in one line).
    """
    out = []
    for spec in specs:
        out.append(_load_one(spec))
    return out


def resolve_plugin_spec(spec: str) -> str:
    """``spec`` as :func:`load_plugins` records it: a file path made absolute, a module
    name unchanged (no import).

    Raises:
        ConfigError: an empty spec, or a ``.py`` path that is not a file.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"--plugin {spec!r}: expected a module name or a path to a .py file")
    spec = spec.strip()
    looks_like_file = spec.endswith(".py") or "/" in spec or "\\" in spec
    if looks_like_file:
        path = Path(spec).expanduser()
        if not path.is_file():
            raise ConfigError(f"--plugin {spec!r}: no such file; accepted a .py file or an importable module name")
        if path.suffix != ".py":
            raise ConfigError(f"--plugin {spec!r}: not a .py file; accepted a .py file or an importable module name")
        return str(path.resolve())
    return spec


def _load_one(spec: str) -> str:
    resolved = resolve_plugin_spec(spec)
    done = _LOADED.get(resolved)
    if done is not None and (done.path is None or done.sha256 is None or file_sha256(done.path) == done.sha256):
        return resolved
    _ensure_builtins()
    if resolved.endswith(".py") and Path(resolved).is_file():
        path = Path(resolved)
        digest = file_sha256(path)
        module_name = file_module_name(path)
        loader_spec = importlib.util.spec_from_file_location(module_name, path)
        if loader_spec is None or loader_spec.loader is None:
            raise ConfigError(f"--plugin {spec!r}: Python cannot load this file")
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[module_name] = module
        try:
            loader_spec.loader.exec_module(module)
        except ConfigError:
            sys.modules.pop(module_name, None)
            raise
        except BaseException as exc:  # noqa: BLE001  (a user's file: name it, do not trace it)
            sys.modules.pop(module_name, None)
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            raise ConfigError(f"--plugin {spec!r}: importing it raised {type(exc).__name__}: {exc}") from None
        _LOADED[resolved] = _Loaded(resolved, module_name, path, digest)
        return resolved
    try:
        module = importlib.import_module(resolved)
    except ConfigError:
        raise
    except ImportError as exc:
        raise ConfigError(f"--plugin {spec!r}: cannot import module {resolved!r} ({exc}); accepted a .py file "
                          "or an importable module name") from None
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"--plugin {spec!r}: importing it raised {type(exc).__name__}: {exc}") from None
    _LOADED[resolved] = _Loaded(resolved, module.__name__, _module_file(module.__name__), None)
    return resolved


def loaded_plugins() -> tuple[str, ...]:
    """The plug-in specs this process has loaded, in order."""
    return tuple(_LOADED)


# ---------------------------------------------------------------------------- identity


def _where(factory: Any) -> str:
    """``module:qualname`` of a factory (how a re-registration is recognised)."""
    module = getattr(factory, "__module__", None) or type(factory).__module__
    qual = getattr(factory, "__qualname__", None) or type(factory).__qualname__
    return f"{module}:{qual}"


def _module_file(module_name: str) -> Path | None:
    module = sys.modules.get(module_name)
    try:
        src = inspect.getsourcefile(module) if module is not None else None
    except TypeError:
        src = None
    return Path(src) if src else None


_SHA_CACHE: dict[tuple[Path, int, int], str] = {}


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes (cached by path, size and modification time)."""
    st = path.stat()
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _SHA_CACHE:
        _SHA_CACHE[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _SHA_CACHE[key]


_DISTRIBUTIONS: list[Mapping[str, list[str]]] = []


def _distribution_version(module_name: str) -> str | None:
    """The version of the installed distribution named as ``module_name``'s top-level
    package, else of the one that holds it (``packages_distributions``, read once per
    process: ~0.4 s here), else the module's ``__version__``, else None."""
    from importlib import metadata

    top = module_name.split(".")[0]
    try:  # the common case, a distribution named as its package (wncs_mj: wncs-mj), without
        return metadata.version(top)  # the scan of every installed distribution's files below
    except metadata.PackageNotFoundError:
        pass
    if not _DISTRIBUTIONS:
        try:
            _DISTRIBUTIONS.append(metadata.packages_distributions())
        except Exception:  # noqa: BLE001  (broken metadata: no versions, not a failure)
            _DISTRIBUTIONS.append({})
    dists = _DISTRIBUTIONS[0].get(top) or []
    for d in dists:
        try:
            return metadata.version(d)
        except metadata.PackageNotFoundError:
            continue
    module = sys.modules.get(module_name)
    version = getattr(module, "__version__", None)
    return str(version) if version is not None else None


def entry_identity(entry: PluginEntry) -> dict[str, Any]:
    """``{"module", "version", "source_sha256", "builtin"}`` of a registered part: the
    factory's module, its distribution's version (None for a file), the sha256 of the
    module's source file (None where it has none); a plug-in file adds ``"file"`` (its
    path) and gives the sha256 of the bytes it was imported from."""
    module = getattr(entry.factory, "__module__", None) or type(entry.factory).__module__
    loaded = next((x for x in _LOADED.values() if x.module == module and x.sha256 is not None), None)
    if loaded is not None:  # a plug-in file: the bytes it was imported from
        return {"module": module, "version": None, "source_sha256": loaded.sha256, "builtin": False,
                "file": str(loaded.path)}
    path = _module_file(module)
    return {"module": module, "version": _distribution_version(module),
            "source_sha256": file_sha256(path) if path is not None and path.is_file() else None,
            "builtin": entry.builtin}


def plugin_identity(config: Any, builtins: bool = True) -> dict[str, Any]:
    """The identity of every part ``config`` (an EvaluationConfig) uses, by kind:
    ``{"sensor_policy": {name: identity}, "controller": {...}, "channel": {...}}``
    (:func:`entry_identity`), plus ``"option_files"``: the sha256 of each plug-in option
    naming an existing file. ``builtins=False`` leaves the built-ins out (the cache keys:
    the package's own code is the run's code)."""
    used = {"sensor_policy": [config.sensor_policy], "controller": list(config.methods),
            "channel": [config.channel]}
    out: dict[str, Any] = {}
    for kind, names in used.items():
        reg = REGISTRIES[kind]
        got = {}
        for n in names:
            e = reg.entry(n)
            if builtins or not e.builtin:
                got[n] = entry_identity(e)
        if got:
            out[kind] = got
    files = option_files(getattr(config, "plugin_options", ()))
    if files:
        out["option_files"] = files
    return out


def option_files(pairs: Iterable[tuple[str, Any]]) -> dict[str, str]:
    """``KIND.KEY`` -> sha256 of each option whose value is a path to an existing file."""
    out = {}
    for key, v in pairs:
        if isinstance(v, str) and v and len(v) < 4096:
            p = Path(v).expanduser()
            try:
                if p.is_file():
                    out[key] = file_sha256(p.resolve())
            except OSError:
                continue
    return out


# ---------------------------------------------------------------------------- built-ins

BUILTIN_MODULES: tuple[str, ...] = ("wncs_mj.wireless.sensor_policy", "wncs_mj.loop.closed_loop",
                                    "wncs_mj.wireless.channel", "wncs_mj.wireless.link")
"""The modules that register the shipped parts, each where it is defined (the Lyapunov
policy; the Koopman and oracle controllers; the channels; the medium accesses), through
the same :meth:`Registry.register` users call. Imported by name on a registry's first
use, as package entry points are, so this module sits under them all."""

_BUILTINS_DONE: list[bool] = []


def _ensure_builtins() -> None:
    if not _BUILTINS_DONE:
        _BUILTINS_DONE.append(True)
        for module in BUILTIN_MODULES:
            importlib.import_module(module)


def is_builtin_module(module: str) -> bool:
    """True for a module of the wncs-mj package itself."""
    return module.split(".")[0] in _BUILTIN_PACKAGES

