"""Test-wide settings: headless MuJoCo, single-threaded torch (xdist runs two workers), the
start-up cache (wncs_mj.cache) in a folder of this session's own, not the user's."""

import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "disable")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["WNCS_CACHE_DIR"] = tempfile.mkdtemp(prefix="wncs-test-cache-")  # (subprocesses inherit it)

import torch  # noqa: E402

torch.set_num_threads(1)


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _plugin_registries_restored():
    """Each test starts and ends with the same plug-in registries: what a test registers
    or loads (``--plugin`` copies of the examples under different paths register the same
    names, which one process refuses) is forgotten after it."""
    from wncs_mj import plugins

    plugins.CONTROLLERS.names()  # built-ins and entry points in place before the snapshot
    entries = {kind: dict(reg._entries) for kind, reg in plugins.REGISTRIES.items()}
    loaded = dict(plugins._LOADED)
    yield
    for kind, reg in plugins.REGISTRIES.items():
        reg._entries.clear()
        reg._entries.update(entries[kind])
    plugins._LOADED.clear()
    plugins._LOADED.update(loaded)
