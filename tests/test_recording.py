"""RunRecorder: what is written to the .rrd equals what was logged, and means the physics.

Files are read back with ``rerun.chunk.RrdReader`` only (not with the recorder's code).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from wncs_mj.errors import ConfigError
from wncs_mj.plants import load_plant
from wncs_mj.recording import SERIES, RecordingHeader, RunRecorder, summarize_recording
from wncs_mj.recording.schema import SERIES_BY_KEY, default_blueprint, series_styles

METHODS = ("proposed", "dkuc")


def header(plant, config, methods, hashes=None) -> RecordingHeader:
    """The recorder's view of an evaluation of ``methods`` with settings ``config``
    (its ``delta``, when it has one, is the threshold drawn beside the error)."""
    delta = config.get("delta") if isinstance(config.get("delta"), (int, float)) else None
    return RecordingHeader(plant, config, methods, dict(hashes or {}), delta)
SIM_IDS = (0, 2)
N_SIMS, T, BLOCK = 3, 60, 25  # blocks [0,25) [25,50) [50,60)
DELTA = 0.3


# ------------------------------------------------------------------------- reading back


def read_rrd(path: Path) -> dict[str, dict]:
    """entity -> {"static": {component: value}, "steps": (n,), "sim_time_ns": (n,), component: list}.

    Temporal rows of every chunk of an entity are concatenated and sorted by step.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # footer-less (killed) files warn
        reader = RrdReader(path)
        chunks = list(reader.stream())
    out: dict[str, dict] = {}
    for chunk in chunks:
        ent = out.setdefault(chunk.entity_path, {"static": {}, "_rows": []})
        rb = chunk.to_record_batch()
        comps = [n for n in rb.schema.names if ":" in n]
        if chunk.is_static:
            for c in comps:
                ent["static"][c] = rb.column(c).to_pylist()[-1]
            continue
        steps = rb.column("step").to_numpy()
        sim_ns = rb.column("sim_time").cast(pa.int64()).to_numpy()
        cols = {c: rb.column(c).to_pylist() for c in comps}
        for i in range(len(steps)):
            ent["_rows"].append((int(steps[i]), int(sim_ns[i]), {c: cols[c][i] for c in comps}))
    for ent in out.values():
        rows = sorted(ent.pop("_rows"), key=lambda r: r[0])
        ent["steps"] = np.array([r[0] for r in rows], dtype=np.int64)
        ent["sim_time_ns"] = np.array([r[1] for r in rows], dtype=np.int64)
        for c in {c for r in rows for c in r[2]}:
            ent[c] = [r[2].get(c) for r in rows]
    return out


def scalars(ent: dict) -> np.ndarray:
    return np.array([v[0] for v in ent["Scalars:scalars"]], dtype=np.float64)


# ------------------------------------------------------------------------- fixtures


def synthetic_trace(plant, rng: np.random.Generator, n: int, t: int) -> dict[str, np.ndarray]:
    """Trace arrays of docs/interfaces.md with random (but physical-range) contents."""
    d, dp = plant.state_dim, plant.control_dim
    return {
        "x_true": rng.uniform(-0.4, 0.4, (n, t + 1, d)),
        "x_tilde": rng.uniform(-0.4, 0.4, (n, t, d)),
        "u_planned": rng.uniform(-1, 1, (n, t, dp)),
        "u_applied": rng.uniform(-1, 1, (n, t, dp)),
        "scheduled": rng.random((n, t)) < 0.5,
        "sc_delivered": rng.random((n, t)) < 0.4,
        "ca_delivered": rng.random((n, t)) < 0.9,
        "aoi": rng.integers(1, 6, (n, t)).astype(np.float64),
        "battery_j": rng.uniform(0, 1, (n, t + 1)),
        "queue": rng.uniform(0, 3, (n, t + 1)),
        "gamma": rng.uniform(0, 1, (n, t)),
        "sc_power_w": rng.uniform(0, 1e-3, (n, t)),
        "cost": rng.uniform(0, 10, (n, t)),
        "error_estimate": rng.uniform(0, 1, (n, t)),
        "error_true": rng.uniform(0, 1, (n, t)),
        "diverged_at": np.array([-1, 7, 41]),
    }


def block_slice(trace: dict[str, np.ndarray], start: int, stop: int) -> dict[str, np.ndarray]:
    return {k: (v if v.ndim == 1 else v[:, start:stop]) for k, v in trace.items()}


@pytest.fixture(scope="module")
def plant():
    return load_plant("double_pendulum_cubic")


@pytest.fixture(scope="module")
def traces(plant):
    rng = np.random.default_rng(1234)
    return {m: synthetic_trace(plant, rng, N_SIMS, T) for m in METHODS}


CONFIG = {"plant": "double_pendulum_cubic", "delta": DELTA, "sims": N_SIMS, "steps": T,
          "methods": list(METHODS), "snr_db": 20.0}
HASHES = {"proposed": "a" * 64, "dkuc": "b" * 64}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, plant, traces):
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    with RunRecorder(path, header(plant, CONFIG, METHODS, HASHES), SIM_IDS) as rec:
        for m in METHODS:
            for start in range(0, T, BLOCK):
                stop = min(start + BLOCK, T)
                rec.on_block(m, start, stop, block_slice(traces[m], start, stop))
    return path, read_rrd(path)


# ------------------------------------------------------------------------- tests


def expected_series_entities(plant, method: str, k: int) -> set[str]:
    root = f"/{method}/sim_{k}"
    ents = set()
    for spec in SERIES:
        if spec.per == "state":
            ents |= {f"{root}/{spec.entity.format(name=s)}" for s in plant.state_names}
        elif spec.per == "control":
            ents |= {f"{root}/{spec.entity.format(name=c)}" for c in plant.control_names}
        else:
            ents.add(f"{root}/{spec.entity}")
    return ents | {f"{root}/error/delta"}


def test_entities_are_grouped_per_method_and_recorded_sim(recorded, plant):
    _, ents = recorded
    for m in METHODS:
        for k in SIM_IDS:
            root = f"/{m}/sim_{k}"
            want = expected_series_entities(plant, m, k) | {
                f"{root}/plant/bodies/pendulum1", f"{root}/plant/bodies/pendulum2",
                f"{root}/plant/tendons/spring",
            }
            assert want <= set(ents), sorted(want - set(ents))
            assert f"{root}/state/theta1/true" in ents
        assert not any(e.startswith(f"/{m}/sim_1/") for e in ents)  # sim 1 not recorded
    assert {"/meta/config", "/meta/plant", "/meta/checkpoints"} <= set(ents)


def test_series_values_equal_logged_arrays_exactly(recorded, plant, traces):
    _, ents = recorded
    for m in METHODS:
        for k in SIM_IDS:
            root = f"/{m}/sim_{k}"
            for spec in SERIES:
                # the logged values: the trace times the spec's scale (SC power in nW), or
                # its log10 (the belief cost's log view); the plain series bit-exact
                arr = spec.values(np.asarray(traces[m][spec.key], dtype=np.float64)[k, :T])
                if spec.per is None:
                    cols = {spec.entity: arr}
                else:
                    names = plant.state_names if spec.per == "state" else plant.control_names
                    cols = {spec.entity.format(name=n): arr[:, j] for j, n in enumerate(names)}
                for sub, want in cols.items():
                    ent = ents[f"{root}/{sub}"]
                    np.testing.assert_array_equal(ent["steps"], np.arange(T))
                    np.testing.assert_array_equal(scalars(ent), want)  # float64, bit-exact
            delta = ents[f"{root}/error/delta"]
            np.testing.assert_array_equal(scalars(delta), np.full(T, DELTA))


def test_two_timelines_step_and_sim_time(recorded, plant):
    _, ents = recorded
    dt_ns = plant.control_period_s * 1e9
    for path, ent in ents.items():
        if len(ent["steps"]) == 0:
            continue
        assert path.startswith(("/proposed/", "/dkuc/"))
        np.testing.assert_array_equal(ent["sim_time_ns"], np.round(ent["steps"] * dt_ns).astype(np.int64))


def test_body_transforms_are_hinge_rotations_about_y(recorded, plant, traces):
    """pendulum i sits at its pivot (+-b/2, 0, 0) and is rotated by theta_i about +y."""
    _, ents = recorded
    i1, i2 = plant.state_names.index("theta1"), plant.state_names.index("theta2")
    for m in METHODS:
        for k in SIM_IDS:
            x = traces[m]["x_true"][k, :T]
            for body, idx, pivot_x in (("pendulum1", i1, 0.2), ("pendulum2", i2, -0.2)):
                ent = ents[f"/{m}/sim_{k}/plant/bodies/{body}"]
                np.testing.assert_array_equal(ent["steps"], np.arange(T))
                trans = np.array([v[0] for v in ent["Transform3D:translation"]])
                quat = np.array([v[0] for v in ent["Transform3D:quaternion"]])
                np.testing.assert_allclose(trans, np.tile([pivot_x, 0, 0], (T, 1)), atol=1e-7)
                th = x[:, idx]
                want = np.stack([0 * th, np.sin(th / 2), 0 * th, np.cos(th / 2)], axis=1)
                np.testing.assert_allclose(quat, want, atol=1e-6)


def test_body_transforms_equal_mujoco_kinematics_in_float32(recorded, plant, traces):
    _, ents = recorded
    data = mujoco.MjData(plant.model)
    bid = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "pendulum2")
    m, k = "dkuc", 2
    ent = ents[f"/{m}/sim_{k}/plant/bodies/pendulum2"]
    for t in (0, 24, 25, 59):
        plant.write_state(data, traces[m]["x_true"][k, t])
        mujoco.mj_kinematics(plant.model, data)
        q = data.xquat[bid]
        np.testing.assert_array_equal(ent["Transform3D:translation"][t][0],
                                      data.xpos[bid].astype(np.float32))
        np.testing.assert_array_equal(ent["Transform3D:quaternion"][t][0],
                                      np.array([q[1], q[2], q[3], q[0]], dtype=np.float32))


def test_spring_line_joins_the_two_spring_sites(recorded, plant, traces):
    """Sites at height s/2 = 0.25 m: (+-0.2 + 0.25 sin theta, 0, 0.25 cos theta)."""
    _, ents = recorded
    i1, i2 = plant.state_names.index("theta1"), plant.state_names.index("theta2")
    m, k = "proposed", 0
    ent = ents[f"/{m}/sim_{k}/plant/tendons/spring"]
    np.testing.assert_array_equal(ent["steps"], np.arange(T))
    x = traces[m]["x_true"][k, :T]
    for t in range(T):
        strips = ent["LineStrips3D:strips"][t]
        assert len(strips) == 1 and len(strips[0]) == 2
        th1, th2 = x[t, i1], x[t, i2]
        want = [[0.2 + 0.25 * math.sin(th1), 0, 0.25 * math.cos(th1)],
                [-0.2 + 0.25 * math.sin(th2), 0, 0.25 * math.cos(th2)]]
        np.testing.assert_allclose(strips[0], want, atol=1e-6)
    style = ents[f"/{m}/sim_{k}/plant/tendons/spring"]["static"]
    assert style["LineStrips3D:radii"][0] == pytest.approx(0.005, rel=1e-6)


def rgba_u32(rgba: np.ndarray) -> int:
    r, g, b, a = (int(round(c * 255)) for c in rgba)
    return (r << 24) | (g << 16) | (b << 8) | a


def test_static_geometry_sizes_and_colours_from_the_model(recorded, plant):
    _, ents = recorded
    model = plant.model
    root = "/proposed/sim_0/plant/bodies"
    rod = ents[f"{root}/pendulum1/rod1"]["static"]
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "rod1")
    assert rod["Capsules3D:lengths"] == pytest.approx([0.5])
    assert rod["Capsules3D:radii"] == pytest.approx([0.01])
    assert rod["Capsules3D:colors"] == [rgba_u32(model.geom_rgba[gid])]
    # capsule runs from its translation along its rotated +z for its length: 0 .. 0.5 m up
    q = rod["Capsules3D:quaternions"][0]
    start = np.array(rod["Capsules3D:translations"][0])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array([q[3], q[0], q[1], q[2]]))
    end = start + rot.reshape(3, 3)[:, 2] * 0.5
    np.testing.assert_allclose(sorted([start[2], end[2]]), [0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose([start[0], end[0]], [0, 0], atol=1e-6)
    bob = ents[f"{root}/pendulum2/bob2"]["static"]
    assert bob["Ellipsoids3D:half_sizes"] == [pytest.approx([0.04] * 3)]
    assert bob["Ellipsoids3D:centers"] == [pytest.approx([0, 0, 0.5])]
    base = ents[f"{root}/world/base"]["static"]
    assert base["Boxes3D:half_sizes"] == [pytest.approx([0.35, 0.05, 0.03])]
    assert base["Boxes3D:centers"] == [pytest.approx([0, 0, -0.03])]
    assert base["Boxes3D:colors"] == [rgba_u32(np.array([0.4, 0.4, 0.4, 1.0]))]


def test_static_metadata_and_blueprint(recorded, plant):
    path, ents = recorded
    config = json.loads(ents["/meta/config"]["static"]["TextDocument:text"][0])
    assert config == CONFIG
    plant_doc = ents["/meta/plant"]["static"]["TextDocument:text"][0]
    assert plant.file_sha256 in plant_doc and str(plant.xml_path) in plant_doc
    ck = ents["/meta/checkpoints"]["static"]["TextDocument:text"][0]
    assert HASHES["proposed"] in ck and HASHES["dkuc"] in ck
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1
    assert reader.store() is not None  # closed file has its footer
    views: list[tuple[str, str]] = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            views.append((rb.column("ViewBlueprint:class_identifier").to_pylist()[-1][0],
                          rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]))
    for m in METHODS:
        for k in SIM_IDS:
            assert ("3D", f"/{m}/sim_{k}/plant") in views
    for doc in ("/meta/plant", "/meta/config", "/meta/checkpoints"):  # one view per document
        assert ("TextDocument", doc) in views
    assert ("TextDocument", "/meta") not in views
    assert RrdReader(path).store() is not None


def test_divergence_event_at_its_step(recorded):
    _, ents = recorded
    ev = ents["/proposed/sim_2/events"]
    np.testing.assert_array_equal(ev["steps"], [41])
    assert ev["TextLog:text"] == [["diverged"]]
    assert "/proposed/sim_0/events" not in ents  # never diverged


def test_series_styles_name_each_series(recorded):
    _, ents = recorded
    st = ents["/proposed/sim_0/state/dtheta2/controller"]["static"]
    assert st["SeriesLines:names"] == ["dtheta2 controller"]
    assert "SeriesPoints:names" in ents["/dkuc/sim_2/comms/scheduled"]["static"]


# ------------------------------------------------------------------------- errors


def test_bad_targets_raise_and_write_nothing(tmp_path, plant):
    with pytest.raises(ConfigError, match=r"\.rrd"):
        RunRecorder(tmp_path / "run.txt", header(plant, CONFIG, METHODS), SIM_IDS)
    with pytest.raises(ConfigError, match="does not exist"):
        RunRecorder(tmp_path / "nope" / "run.rrd", header(plant, CONFIG, METHODS), SIM_IDS)
    with pytest.raises(ConfigError, match="sim_ids"):
        RunRecorder(tmp_path / "a.rrd", header(plant, CONFIG, METHODS), (0, 0))
    with pytest.raises(ConfigError, match="methods"):
        RunRecorder(tmp_path / "a.rrd", header(plant, CONFIG, ()), SIM_IDS)
    with pytest.raises(TypeError, match="JSON"):
        RunRecorder(tmp_path / "a.rrd", header(plant, {"bad": object()}, METHODS), SIM_IDS)
    assert list(tmp_path.iterdir()) == []


def test_bad_blocks_raise(tmp_path, plant, traces):
    tr = traces["proposed"]
    with RunRecorder(tmp_path / "a.rrd", header(plant, CONFIG, METHODS), SIM_IDS) as rec:
        with pytest.raises(ConfigError, match="unknown method 'oracle'"):
            rec.on_block("oracle", 0, 10, block_slice(tr, 0, 10))
        with pytest.raises(ConfigError, match="x_tilde"):
            bad = block_slice(tr, 0, 10) | {"x_tilde": tr["x_tilde"][:, :9]}
            rec.on_block("proposed", 0, 10, bad)
        with pytest.raises(ConfigError, match="out of range"):
            rec.on_block("proposed", 0, 10, {k: v[:2] for k, v in block_slice(tr, 0, 10).items()})
        rec.on_block("proposed", 0, 10, block_slice(tr, 0, 10))
        with pytest.raises(ConfigError, match="overlaps"):
            rec.on_block("proposed", 5, 15, block_slice(tr, 5, 15))
    with pytest.raises(RuntimeError, match="closed"):
        rec.on_block("proposed", 10, 20, block_slice(tr, 10, 20))


def test_existing_stream_target_is_left_open(tmp_path, plant, traces):
    stream = rr.RecordingStream("wncs_test", recording_id="given")
    path = tmp_path / "given.rrd"
    stream.save(path)
    with pytest.raises(ConfigError, match="connect"):
        RunRecorder(stream, header(plant, CONFIG, METHODS), SIM_IDS, connect=True)
    rec = RunRecorder(stream, header(plant, CONFIG, ("proposed",)), (1,))
    rec.on_block("proposed", 0, 5, block_slice(traces["proposed"], 0, 5))
    rec.close()
    stream.log("/after_close", rr.TextDocument("still mine"), static=True)  # stream still usable
    stream.disconnect()
    ents = read_rrd(path)
    np.testing.assert_array_equal(scalars(ents["/proposed/sim_1/cost/J"]),
                                  traces["proposed"]["cost"][1, :5])
    assert "/after_close" in ents
    assert RrdReader(path).recordings()[0].recording_id == "given"


def test_non_finite_states_record_without_poses_failing(tmp_path, plant, traces):
    tr = {k: np.array(v, copy=True) for k, v in block_slice(traces["proposed"], 0, 6).items()}
    tr["x_true"][0, 3:] = np.nan
    path = tmp_path / "nan.rrd"
    with RunRecorder(path, header(plant, CONFIG, ("proposed",)), (0,)) as rec:
        rec.on_block("proposed", 0, 6, tr)
    ents = read_rrd(path)
    spring = ents["/proposed/sim_0/plant/tendons/spring"]["LineStrips3D:strips"]
    assert [len(s) for s in spring] == [1, 1, 1, 0, 0, 0]
    trans = np.array([v[0] for v in ents["/proposed/sim_0/plant/bodies/pendulum1"]["Transform3D:translation"]])
    assert np.all(np.isfinite(trans[:3])) and np.all(np.isnan(trans[3:]))


# ------------------------------------------------------------------------- streaming


WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from wncs_mj.plants import load_plant
    from wncs_mj.recording import RecordingHeader, RunRecorder
    sys.path.insert(0, {tests!r})
    from test_recording import synthetic_trace, block_slice
    plant = load_plant("double_pendulum_cubic")
    trace = synthetic_trace(plant, np.random.default_rng(7), 2, 200)
    rec = RunRecorder({path!r}, RecordingHeader(plant, {{"delta": 0.3}}, ["proposed", "dkuc"], delta=0.3),
                      [1], chunk_steps={chunk_steps})
    try:
        for start in range(0, 150, 50):
            rec.on_block("proposed", start, start + 50, block_slice(trace, start, start + 50))
        print("blocks written", flush=True)
        time.sleep(120)  # the run goes on (and is interrupted here)
        rec.on_block("dkuc", 0, 50, block_slice(trace, 0, 50))
        rec.finish()
    finally:
        rec.close()  # what `wncs evaluate --record` does on Ctrl-C
    """
)


def test_killed_writer_leaves_a_readable_prefix(tmp_path, plant):
    path = tmp_path / "killed.rrd"
    script = WRITER.format(tests=str(Path(__file__).parent), path=str(path), chunk_steps=50)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "blocks written", line
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    ents = read_rrd(path)
    trace = synthetic_trace(plant, np.random.default_rng(7), 2, 200)
    for key, sub in (("cost", "cost/J"), ("queue", "scheduler/queue")):
        ent = ents[f"/proposed/sim_1/{sub}"]
        np.testing.assert_array_equal(ent["steps"], np.arange(150))
        np.testing.assert_array_equal(scalars(ent), trace[key][1, :150])
    assert len(ents["/proposed/sim_1/plant/bodies/pendulum1"]["steps"]) == 150
    assert "/meta/config" in ents
    summary = summarize_recording(path)
    assert not summary.complete and not summary.footer
    assert summary.methods == {"proposed": (1,)} and summary.planned == ("dkuc", "proposed")


def _default_sigint() -> None:
    """In the child: the default SIGINT action. A test run started in the background
    (``cmd &`` in a non-interactive shell) ignores SIGINT, and children inherit that, so
    the Ctrl-C these tests send would never arrive."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_interrupted_run_is_incomplete_and_lists_only_methods_with_data(tmp_path, plant):
    """Ctrl-C mid-run: the writer closes the file (footer, buffered steps sent) but never
    writes the completion marker, so the file reads as incomplete with one method."""
    path = tmp_path / "interrupted.rrd"
    script = WRITER.format(tests=str(Path(__file__).parent), path=str(path), chunk_steps=1000)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, preexec_fn=_default_sigint,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "blocks written", line
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "KeyboardInterrupt" in err
    summary = summarize_recording(path)
    assert summary.footer and not summary.complete
    assert summary.methods == {"proposed": (1,)} and summary.method_steps == {"proposed": (0, 149)}
    lines = "\n".join(summary.lines())
    assert "incomplete" in lines and "method proposed" in lines and "method dkuc" not in lines
    assert "no data for: dkuc" in lines


def test_close_without_finish_is_incomplete_and_finish_marks_complete(tmp_path, plant, traces):
    for finish in (False, True):
        path = tmp_path / f"run_{finish}.rrd"
        rec = RunRecorder(path, header(plant, CONFIG, METHODS), SIM_IDS)
        rec.on_block("proposed", 0, 25, block_slice(traces["proposed"], 0, 25))
        rec.finish() if finish else rec.close()
        s = summarize_recording(path)
        assert s.footer and s.complete is finish
        assert list(s.methods) == ["proposed"] and s.steps == (0, 24)


# ------------------------------------------------------------------------- live viewer


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_to_absent_viewer_is_a_config_error_before_writing(tmp_path, plant):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    with pytest.raises(ConfigError, match="no rerun viewer listening"):
        RunRecorder(tmp_path / "a.rrd", header(plant, CONFIG, METHODS), SIM_IDS, connect=url)
    with pytest.raises(ConfigError, match="not a rerun gRPC url"):
        RunRecorder(tmp_path / "a.rrd", header(plant, CONFIG, METHODS), SIM_IDS, connect="http://x")
    assert list(tmp_path.iterdir()) == []


def test_connect_streams_to_a_viewer_and_the_file_survives_its_loss(tmp_path, plant, traces):
    """A headless `rerun --save` stands in for the viewer; it is stopped half-way."""
    import socket
    import time

    port = free_port()
    received = tmp_path / "viewer.rrd"
    exe = Path(sys.executable).with_name("rerun")
    server = subprocess.Popen([str(exe), "--port", str(port), "--save", str(received)], preexec_fn=_default_sigint,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                time.sleep(0.05)
        tr = traces["proposed"]
        rec = RunRecorder(tmp_path / "run.rrd", header(plant, CONFIG, ("proposed",)), (0,),
                          connect=f"rerun+http://127.0.0.1:{port}/proxy")
        rec.on_block("proposed", 0, 30, block_slice(tr, 0, 30))
        server.send_signal(signal.SIGINT)
        server.wait(timeout=20)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rec.on_block("proposed", 30, 45, block_slice(tr, 30, 45))
            rec.on_block("proposed", 45, 60, block_slice(tr, 45, 60))
            rec.close()
        assert sum("viewer unreachable" in str(w.message) for w in caught) <= 1
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    viewer_side = read_rrd(received)["/proposed/sim_0/cost/J"]
    np.testing.assert_array_equal(viewer_side["steps"], np.arange(30))
    np.testing.assert_array_equal(scalars(viewer_side), tr["cost"][0, :30])
    file_side = read_rrd(tmp_path / "run.rrd")["/proposed/sim_0/cost/J"]
    np.testing.assert_array_equal(scalars(file_side), tr["cost"][0, :T])


# ------------------------------------------------------------------------- chunks, layout, styles


def test_one_chunk_per_entity_and_sim_however_many_blocks(recorded):
    """3 blocks per method arrive; each series entity of each sim gets one temporal chunk."""
    path, _ = recorded
    temporal: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static and not chunk.entity_path.startswith("/__"):
            temporal[chunk.entity_path] = temporal.get(chunk.entity_path, 0) + 1
    assert temporal and max(temporal.values()) == 1
    per_sim = len([e for e in temporal if e.startswith("/proposed/sim_0/")])
    assert len(temporal) <= per_sim * len(METHODS) * len(SIM_IDS) + 2  # + divergence events


def _views(container) -> list:
    out = []
    for c in container.contents:
        out += _views(c) if hasattr(c, "contents") and not hasattr(c, "origin") else [c]
    return out


def _selected(view, entities) -> list[str]:
    """The series entities a view's contents select (exact paths and ``prefix/**``)."""
    sel = []
    for e in entities:
        for pattern in view.contents:
            if e == pattern or (pattern.endswith("/**") and e.startswith(pattern[:-3] + "/")):
                sel.append(e)
                break
    return sel


def _unit_of(plant, entity: str) -> str:
    """The unit of a series entity below a sim root."""
    parts = entity.split("/")
    if parts[0] == "state":
        return plant.state_units()[plant.state_names.index(parts[1])]
    if entity == "error/delta":
        return SERIES_BY_KEY["error_true"].unit
    if parts[0] == "action":
        return SERIES_BY_KEY["u_applied"].unit
    spec = next(s for s in SERIES if s.entity == entity)
    return spec.unit


@pytest.mark.parametrize("plant_name", ["double_pendulum_cubic", "cartpole"])
def test_no_view_mixes_units_and_legends_hide_on_single_series(plant_name):
    plant = load_plant(plant_name)
    methods, sims = ("proposed", "oracle"), (0, 1)
    bp = default_blueprint(plant, methods, sims)
    styles = {(m, k): series_styles(plant, m, i, True) for i, m in enumerate(methods) for k in sims}
    all_entities = {f"/{m}/sim_{k}/{s.entity}": s for (m, k), st in styles.items() for s in st}
    checked = 0
    for view in _views(bp.root_container):
        if view.class_identifier != "TimeSeries":
            continue
        sel = _selected(view, all_entities)
        assert sel, view.name
        units = {_unit_of(plant, e.split("/", 3)[3]) for e in sel}
        assert len(units) == 1, (view.name, units)
        legend = view.properties["PlotLegend"]
        hidden = legend.visible.as_arrow_array().to_pylist() == [False]
        if str(view.name).startswith("state"):
            # no legend over the state curves: the title names every entry's colour
            names = {e.split("/")[-2] for e in sel}
            assert hidden and all(n in str(view.name) for n in names), view.name
        else:
            assert hidden == (len(sel) == 1), view.name
        checked += 1
    assert checked >= 10
    state_views = [v.name for v in _views(bp.root_container) if str(v.name).startswith("state")]
    assert len(state_views) == len(set(plant.state_units())) * len(methods) * len(sims)


def test_each_method_has_its_own_colour_and_label_in_comparison_views(recorded, plant):
    _, ents = recorded
    bp = default_blueprint(plant, METHODS, SIM_IDS)
    compare = bp.root_container.contents[0]
    views = [v for v in _views(compare) if v.class_identifier == "TimeSeries"]
    assert len(views) == 3
    for view in views:
        sel = [p for p in ents if _selected(view, [p]) and "Scalars:scalars" in ents[p]]
        assert len(sel) == len(METHODS), view.name
        colors = [tuple(ents[p]["static"]["SeriesLines:colors"]) for p in sel]
        names = [ents[p]["static"]["SeriesLines:names"][0] for p in sel]
        assert len(set(colors)) == len(METHODS), (view.name, colors)
        assert sorted(n.split()[0] for n in names) == sorted(METHODS)


def test_state_and_control_components_have_distinct_colours(recorded, plant):
    _, ents = recorded
    root = "/proposed/sim_0"
    for kind, names, subs in (("state", plant.state_names, ("true", "controller")),
                              ("action", plant.control_names, ("applied", "planned"))):
        for sub in subs:
            colors = [tuple(ents[f"{root}/{kind}/{n}/{sub}"]["static"]["SeriesLines:colors"]) for n in names]
            assert len(set(colors)) == len(names), (kind, sub, colors)
        true_c = ents[f"{root}/{kind}/{names[0]}/{subs[0]}"]["static"]["SeriesLines:colors"]
        other_c = ents[f"{root}/{kind}/{names[0]}/{subs[1]}"]["static"]["SeriesLines:colors"]
        assert true_c != other_c  # belief / plan in a tint of the component's colour
    markers = {ents[f"{root}/comms/{e}"]["static"]["SeriesPoints:markers"][0]
               for e in ("scheduled", "sc_delivered", "ca_delivered")}
    assert len(markers) == 3


@pytest.mark.parametrize("plant_name", ["double_pendulum_cubic", "cartpole"])
def test_plant_cameras_frame_the_whole_reach_and_follow_a_cart(plant_name):
    """Each plant view's camera sees the sphere the plant can reach (fallen or upright),
    and on a plant with a slide joint it follows the sliding body."""
    from wncs_mj.recording.geometry import plant_frame
    from wncs_mj.recording.schema import CAMERA_MARGIN

    plant = load_plant(plant_name)
    bp = default_blueprint(plant, ("proposed", "oracle"), (0,))
    q = plant.qpos_qvel_from_state(np.asarray(plant.target_state, float)[None])[0][0]
    frame = plant_frame(plant.model, q)
    # the reach covers the links hanging straight down as well as upright
    assert frame.radius_m >= 0.5
    views = [v for v in _views(bp.root_container) if v.class_identifier == "3D"]
    assert views
    for view in views:
        eye = view.properties["EyeControls3D"]
        pos = np.array(eye.position.as_arrow_array().to_pylist()[0])
        target = np.array(eye.look_target.as_arrow_array().to_pylist()[0])
        assert np.linalg.norm(pos - target) >= CAMERA_MARGIN * frame.radius_m * 0.99
        tracking = eye.tracking_entity.as_arrow_array().to_pylist() if eye.tracking_entity else []
        if plant_name == "cartpole":
            assert tracking and tracking[0].endswith("/plant/bodies/cart")
        else:
            assert not tracking or tracking == [None]
