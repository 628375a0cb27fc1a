"""Tests of vicdmp.report.recording: a synthetic rollout written to .rrd and read back with RrdReader."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.errors import InputError
from vicdmp.report.criterion import pour_outcome
from vicdmp.sim.pour import pour_parcels
from vicdmp.report.recording import DEFAULT_STIFFNESS_SCALE, frame_indices, read_back, record_rollout
from vicdmp.sim.scene import build_model

CONFIG = config_copy()
SCENE = CONFIG["scene"]
BOTTLE = SCENE["bottles"]["plastic"]
RATE = 50.0

_SMALL_XML = """
<mujoco>
  <worldbody>
    <geom name="table" type="box" size="0.6 0.7 0.02" pos="0.5 0 -0.02"/>
    <body name="shelf" pos="1.0 0.2 0.1" quat="0.9238795 0.2209424 0.0915158 0.2997174">
      <geom name="post0" type="cylinder" size="0.02 0.1" pos="0.1 0 0" quat="0.7071068 0.7071068 0 0"/>
      <geom name="post1" type="cylinder" size="0.02 0.1" pos="-0.1 0 0"/>
      <geom type="sphere" size="0.03" pos="0 0.1 0"/>
    </body>
    <body name="link1" pos="0 0 0.3">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom name="l1" type="capsule" size="0.04 0.1" pos="0 0 0.1"/>
      <body name="link2" pos="0 0 0.2">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom name="l2" type="cylinder" size="0.03 0.15" pos="0.15 0 0" quat="0.7071068 0 0.7071068 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _scene_model() -> mujoco.MjModel:
    return build_model(CONFIG["robot"], SCENE, BOTTLE)


def _synthetic_log(n_joints: int, n: int = 11000, dt: float = 1e-3) -> pd.DataFrame:
    t = np.arange(n) * dt
    df = pd.DataFrame({"t": t})
    q_home = np.array(CONFIG["robot"]["q_home"])[:n_joints]
    for i in range(n_joints):
        df[f"q{i}"] = q_home[i] + 0.3 * np.sin(0.5 * t + i)
    c = np.asarray(SCENE["cups"]["middle"], float)
    z_rim = c[2] + SCENE["cup"]["height"]
    # TCP path ends holding the mouth above the middle cup; the bottle points down for t in [6, 8).
    s = np.clip(t / 5.0, 0.0, 1.0)[:, None]
    mouth = (1 - s) * np.array([0.4, 0.0, 0.4]) + s * np.array([c[0], c[1], z_rim + 0.05])
    down = (t >= 6.0) & (t < 8.0)
    phi = np.where(down, np.pi / 2, -np.pi / 2)  # about +y: +x_ee -> -z (down) or +z (upright)
    quat = np.stack([np.cos(phi / 2), 0 * t, np.sin(phi / 2), 0 * t], axis=1)
    axis = np.stack([0 * t, 0 * t, np.where(down, -1.0, 1.0)], axis=1)
    tcp = mouth - BOTTLE["mouth"][0] * axis
    for i, a in enumerate("xyz"):
        df[f"p_ref_{a}"] = tcp[:, i] + 0.002 * np.sin(t)
        df[f"p_{a}"] = tcp[:, i]
        df[f"mouth_{a}"] = mouth[:, i]
    for i, a in enumerate("wxyz"):
        df[f"q_ref_{a}"] = quat[:, i]
        df[f"q_{a}"] = quat[:, i]
    for j, a in enumerate(["x", "y", "z", "rx", "ry", "rz"]):
        df[f"e_{a}"] = 0.001 * (j + 1) * np.cos(t + j)
        df[f"k_{a}"] = (200.0 + 350.0 * t / t[-1]) if j < 3 else (10.0 + 10.0 * t / t[-1])
    for i in range(7):
        df[f"tau{i}"] = np.sin(t * (i + 1))
    df["f_contact"] = 0.0
    df["f_cup"] = 0.0
    df["f_table"] = 0.0
    df["tilt"] = np.where(down, np.pi, 0.0)
    df["saturated"] = False
    return df


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    model = _scene_model()
    n_joints = 7 if model.njnt >= 7 else model.njnt
    log_df = _synthetic_log(n_joints)
    parcels = pour_parcels(log_df, SCENE, BOTTLE, "middle")
    outcome = pour_outcome(log_df, parcels, SCENE, BOTTLE, spill_tolerance=0.05, contact_force_max=0.75)
    path = tmp_path_factory.mktemp("rec") / "rollout.rrd"
    record_rollout(path, log_df, model, outcome=outcome, stream=parcels, rate_hz=RATE, recording_name="synthetic")
    return {"path": path, "log": log_df, "model": model, "parcels": parcels, "outcome": outcome,
            "rb": read_back(path)}


def test_time_series_equal_the_log_at_the_recorded_rate(recorded):
    rb, log_df = recorded["rb"], recorded["log"]
    t = log_df["t"].to_numpy()
    rows = frame_indices(t, RATE)
    assert rows.size == 551  # 0 .. 10.98 s at 50 Hz, plus the last row (10.999 s)
    for ent in ["/plots/torque", "/plots/stiffness/translation", "/plots/error/position", "/world/stiffness"]:
        np.testing.assert_allclose(rb[ent]["sim_time"], t[rows], atol=1e-9)
    np.testing.assert_allclose(np.diff(rb["/plots/torque"]["sim_time"][:-1]), 1.0 / RATE, atol=1e-9)
    assert rb["/plots/torque"]["sim_time"][-1] == pytest.approx(t[-1])
    np.testing.assert_allclose(rb["/plots/torque"]["Scalars:scalars"], log_df[[f"tau{i}" for i in range(7)]].to_numpy()[rows])
    np.testing.assert_allclose(rb["/plots/stiffness/translation"]["Scalars:scalars"],
                               log_df[["k_x", "k_y", "k_z"]].to_numpy()[rows])
    np.testing.assert_allclose(rb["/plots/stiffness/rotation"]["Scalars:scalars"],
                               log_df[["k_rx", "k_ry", "k_rz"]].to_numpy()[rows])
    e = log_df[["e_x", "e_y", "e_z", "e_rx", "e_ry", "e_rz"]].to_numpy()[rows]
    np.testing.assert_allclose(rb["/plots/error/position"]["Scalars:scalars"], 1e3 * np.linalg.norm(e[:, :3], axis=1))
    np.testing.assert_allclose(rb["/plots/error/orientation"]["Scalars:scalars"],
                               np.degrees(np.linalg.norm(e[:, 3:], axis=1)))
    np.testing.assert_allclose(rb["/plots/tilt"]["Scalars:scalars"], np.degrees(log_df["tilt"].to_numpy()[rows]))
    # Stiffness ellipsoid: at the actual TCP, half-sizes proportional to k (float32 in the file).
    np.testing.assert_allclose(rb["/world/stiffness"]["Ellipsoids3D:centers"],
                               log_df[["p_x", "p_y", "p_z"]].to_numpy()[rows], atol=1e-6)
    np.testing.assert_allclose(rb["/world/stiffness"]["Ellipsoids3D:half_sizes"],
                               DEFAULT_STIFFNESS_SCALE * log_df[["k_x", "k_y", "k_z"]].to_numpy()[rows], rtol=1e-6)


def test_entities_blueprint_and_name_exist(recorded):
    rb, model = recorded["rb"], recorded["model"]
    assert rb["_blueprint"] >= 1
    assert rb["_recording"] == "vicdmp"
    assert rb["/__properties"]["static"]["RecordingInfo:name"] == ["synthetic"]
    assert "LineStrips3D:strips" in rb["/world/paths/reference"]["static"]
    assert "LineStrips3D:strips" in rb["/world/paths/actual"]["static"]
    assert "Ellipsoids3D:half_sizes" in rb["/world/stiffness"]
    assert "Transform3D:translation" in rb["/world/tcp/actual"]
    assert "Boxes3D:half_sizes" in rb["/world/scene/table"]["static"]
    assert "TextDocument:text" in rb["/outcome"]  # on the timeline: see test_outcome_text_appears_when_the_last_parcel_has_landed
    n_mesh = sum(1 for v in rb.values() if isinstance(v, dict) and "Mesh3D:vertex_positions" in v["static"])
    assert n_mesh == int(np.sum(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
    moving = [k for k, v in rb.items() if k.startswith("/world/bodies/") and k.count("/") == 3]
    assert len(moving) >= 2 and all(rb[k]["sim_time"].size == 551 for k in moving)


_PRIMITIVES = ("Boxes3D", "Cylinders3D", "Ellipsoids3D", "Capsules3D")


def _geom_id(model: mujoco.MjModel, name: str) -> int:
    g = int(name[4:]) if name.startswith("geom") and name[4:].isdigit() else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    assert g >= 0, name
    return g


def _recorded_geom_poses(rb: dict, model: mujoco.MjModel, frame: int) -> dict[int, tuple[np.ndarray, np.ndarray, str]]:
    """World pose (p, R) and entity of every recorded geom at ``frame``: body transform (per frame) ∘ geom pose (static).

    Meshes carry their pose as the entity's Transform3D; primitives as instance
    poses (centers / quaternions; a capsule's translation is its -z end),
    named by their labels.
    """
    poses: dict[int, tuple[np.ndarray, np.ndarray, str]] = {}
    for key, ent in rb.items():
        if not (isinstance(ent, dict) and (key.startswith("/world/scene/") or (key.startswith("/world/bodies/") and key.count("/") == 4))):
            continue
        if key.startswith("/world/bodies/"):
            body = rb[key.rsplit("/", 1)[0]]
            p_b, R_b = body["Transform3D:translation"][frame], _matrix_xyzw(body["Transform3D:quaternion"][frame])
        else:
            p_b, R_b = np.zeros(3), np.eye(3)
        static = ent["static"]
        if "Mesh3D:vertex_positions" in static:
            g = _geom_id(model, key.rsplit("/", 1)[1])
            assert g not in poses, key
            R_g = _matrix_xyzw(static["Transform3D:quaternion"][0, 0])
            poses[g] = (p_b + R_b @ static["Transform3D:translation"][0, 0], R_b @ R_g, key)
            continue
        kinds = [k for k in _PRIMITIVES if f"{k}:labels" in static]
        assert len(kinds) == 1, (key, sorted(static))
        kind = kinds[0]
        quats = static[f"{kind}:quaternions"][0]
        if kind == "Capsules3D":
            lengths = static["Capsules3D:lengths"][0]
            centers = np.array([t + 0.5 * L * _matrix_xyzw(q)[:, 2]
                                for t, q, L in zip(static["Capsules3D:translations"][0], quats, lengths)])
        else:
            centers = static[f"{kind}:centers"][0]
        labels = static[f"{kind}:labels"]
        assert len(labels) == len(centers) == len(quats), key
        for label, c, q in zip(labels, centers, quats):
            g = _geom_id(model, label)
            assert g not in poses, (key, label)
            poses[g] = (p_b + R_b @ c, R_b @ _matrix_xyzw(q), key)
    return poses


def _check_geoms_where_mujoco_puts_them(rb: dict, model: mujoco.MjModel, qpos: np.ndarray, qpos_addr, frame: int) -> int:
    data = mujoco.MjData(model)
    data.qpos[qpos_addr] = qpos
    mujoco.mj_kinematics(model, data)
    poses = _recorded_geom_poses(rb, model, frame)
    drawn = {g for g in range(model.ngeom) if int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)}
    assert set(poses) == drawn  # every geom exactly once
    for g, (pos, R, key) in poses.items():
        np.testing.assert_allclose(pos, data.geom_xpos[g], atol=1e-5, err_msg=key)
        np.testing.assert_allclose(R, data.geom_xmat[g].reshape(3, 3), atol=1e-5, err_msg=key)
        # Geoms below a logged (arm) joint move with their body; the others are placed in the world (a free
        # cup too: the log holds the arm's joints only, so a cup is drawn where it stands at the start).
        b, below_joint = int(model.geom_bodyid[g]), False
        while b > 0:
            j0, nj = int(model.body_jntadr[b]), int(model.body_jntnum[b])
            below_joint |= any(int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_FREE) for j in range(j0, j0 + nj))
            b = int(model.body_parentid[b])
        assert key.startswith("/world/bodies/" if below_joint else "/world/scene/"), key
    return len(poses)


def test_recorded_geoms_are_where_mujoco_puts_them(recorded):
    """Body transform (per frame) ∘ geom pose (static) == MuJoCo's geom pose at that frame, for every geom."""
    rb, model, log_df = recorded["rb"], recorded["model"], recorded["log"]
    rows = frame_indices(log_df["t"].to_numpy(), RATE)
    jcols = [c for c in log_df.columns if c.startswith("q") and c[1:].isdigit()]
    scalar = [j for j in range(model.njnt) if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)][: len(jcols)]
    addr = [model.jnt_qposadr[j] for j in scalar]
    for frame in (0, 300, rows.size - 1):
        checked = _check_geoms_where_mujoco_puts_them(rb, model, log_df[jcols].to_numpy()[rows[frame]], addr, frame)
    assert checked == model.ngeom
    # The shapes: sizes of the boxes and cylinders are MuJoCo's (half sizes, half lengths).
    for key, ent in rb.items():
        if isinstance(ent, dict) and "Boxes3D:labels" in ent["static"]:
            g = [_geom_id(model, n) for n in ent["static"]["Boxes3D:labels"]]
            np.testing.assert_allclose(ent["static"]["Boxes3D:half_sizes"][0], model.geom_size[g], rtol=1e-6, err_msg=key)
        if isinstance(ent, dict) and "Cylinders3D:labels" in ent["static"]:
            g = [_geom_id(model, n) for n in ent["static"]["Cylinders3D:labels"]]
            np.testing.assert_allclose(ent["static"]["Cylinders3D:radii"][0], model.geom_size[g, 0], rtol=1e-6, err_msg=key)
            np.testing.assert_allclose(ent["static"]["Cylinders3D:lengths"][0], 2 * model.geom_size[g, 1], rtol=1e-6, err_msg=key)
    # Numbered families (cup_left_wall0..15) are drawn as one entity; a lone geom keeps its name.
    assert len(rb["/world/scene/cup_middle_wall"]["static"]["Boxes3D:labels"]) == 16
    assert rb["/world/scene/table"]["static"]["Boxes3D:labels"] == ["table"]


def test_capsules_and_cylinders_of_a_small_arm_are_where_mujoco_puts_them(tmp_path):
    model = mujoco.MjModel.from_xml_string(_SMALL_XML)
    t = np.arange(0.0, 0.2001, 0.02)
    log_df = pd.DataFrame({"t": t, "q0": 0.8 * np.sin(5 * t), "q1": 0.5 * np.cos(3 * t)})
    rb = read_back(record_rollout(tmp_path / "small.rrd", log_df, model, rate_hz=RATE, blueprint=False))
    assert "Capsules3D:lengths" in rb["/world/bodies/link1/l1"]["static"]
    assert rb["/world/scene/post"]["static"]["Cylinders3D:labels"] == ["post0", "post1"]
    sphere = int(np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE)[0])  # unnamed, alone: geom<id>
    np.testing.assert_allclose(rb[f"/world/scene/geom{sphere}"]["static"]["Ellipsoids3D:half_sizes"][0], [[0.03] * 3], rtol=1e-6)
    for frame in range(t.size):
        n = _check_geoms_where_mujoco_puts_them(rb, model, log_df[["q0", "q1"]].to_numpy()[frame], [0, 1], frame)
    assert n == model.ngeom


def test_liquid_stream_is_recorded_while_pouring(recorded):
    rb, parcels, log_df = recorded["rb"], recorded["parcels"], recorded["log"]
    assert recorded["outcome"]["success"], recorded["outcome"]["reason"]
    t = log_df["t"].to_numpy()[frame_indices(log_df["t"].to_numpy(), RATE)]
    _, lengths = parcels.positions_at(t)
    stream = rb["/world/liquid/stream"]
    np.testing.assert_allclose(stream["sim_time"], t, atol=1e-9)
    got = [len(p) for p in stream["Points3D:positions"]]
    assert got == lengths.tolist()
    assert sum(got) > 0 and got[0] == 0 and got[-1] == 0
    # Every parcel's landing point is logged at the time it lands, none before the pour.
    landing = rb["/world/liquid/landing"]
    t_land = parcels.t0 + parcels.t_flight
    np.testing.assert_allclose(landing["sim_time"], np.sort(t_land), atol=1e-9)
    assert landing["sim_time"][0] > 6.0 and len(landing["Points3D:positions"]) == parcels.n
    np.testing.assert_allclose(landing["Points3D:positions"], parcels.landing[np.argsort(t_land, kind="stable")],
                               atol=1e-6)
    # Liquid fractions: released and landed in the cup, % of the pour, at the recorded frames.
    liquid = rb["/plots/liquid"]["Scalars:scalars"]
    assert liquid.shape == (t.size, 2) and liquid[0].tolist() == [0.0, 0.0] and liquid[-1].tolist() == pytest.approx([100.0, 100.0], abs=1e-9)
    mid = np.searchsorted(t, 7.0)
    assert liquid[mid, 0] == pytest.approx(100.0 * np.sum(parcels.t0 <= t[mid]) / parcels.n)
    assert np.all(np.diff(liquid, axis=0) >= 0) and np.all(liquid[:, 1] <= liquid[:, 0])


def test_outcome_text_appears_when_the_last_parcel_has_landed(recorded):
    doc = recorded["rb"]["/outcome"]
    t_last = float(np.max(recorded["parcels"].t0 + recorded["parcels"].t_flight))
    np.testing.assert_allclose(doc["sim_time"], [0.0, t_last], atol=1e-9)
    assert doc["TextDocument:text"][0].startswith("# Pour in progress")
    assert "SUCCESS" not in doc["TextDocument:text"][0] and "**SUCCESS**" in doc["TextDocument:text"][1]


def _blueprint_views(path) -> dict[str, dict]:
    """The views of a recording's embedded blueprint: name -> components of the view's entities."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    comps: dict[str, dict] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        entry = comps.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name not in chunk.timeline_names:
                entry[name] = batch.column(name).to_pylist()[-1]
    views = {}
    for ent, c in comps.items():
        if ent.startswith("/view/") and ent.count("/") == 2 and "ViewBlueprint:display_name" in c:
            views[c["ViewBlueprint:display_name"][0]] = {k: v for e, v in comps.items() if e.startswith(ent) for k, v in v.items()} | c
            views[c["ViewBlueprint:display_name"][0]]["_id"] = ent
            views[c["ViewBlueprint:display_name"][0]]["_all"] = {e: v for e, v in comps.items() if e.startswith(ent)}
    return views


def test_blueprint_shows_tilt_liquid_seven_torques_and_a_side_camera(recorded):
    views = _blueprint_views(recorded["path"])
    names = list(views)
    assert "pour: bottle tilt (deg), liquid (% of the pour)" in names
    assert "joint torques (N·m)" in names
    assert not any(n.startswith("contact") for n in names)  # all-zero contact forces get no panel
    scene = [n for n in names if n.startswith("scene")][0]
    assert scene == "scene (stiffness ellipsoid: 1 cm per 50 N/m)"
    rb = recorded["rb"]
    assert rb["/plots/torque"]["static"]["SeriesLines:names"] == [f"joint {i}" for i in range(1, 8)]
    # The camera looks at the point between the mouth at the largest tilt and the target cup's rim.
    flat = {k: v for e in views[scene]["_all"].values() for k, v in e.items()}
    look = np.array(flat["EyeControls3D:look_target"][0] if isinstance(flat["EyeControls3D:look_target"][0], list)
                    else flat["EyeControls3D:look_target"])
    log_df = recorded["log"]
    tilt = log_df["tilt"].to_numpy()
    mouth = log_df[["mouth_x", "mouth_y", "mouth_z"]].to_numpy()[tilt >= tilt.max() - np.radians(10.0)].mean(axis=0)
    c = np.asarray(SCENE["cups"]["middle"], float) + [0.0, 0.0, SCENE["cup"]["height"]]
    np.testing.assert_allclose(look.ravel(), 0.5 * (mouth + c), atol=1e-5)
    eye = np.array(flat["EyeControls3D:position"]).ravel()
    assert abs(eye[2] - look.ravel()[2]) < 0.5 * np.linalg.norm(eye - look.ravel())  # from the side, not from above
    assert np.linalg.norm(eye[:2]) > np.linalg.norm(look.ravel()[:2])  # from beyond the target, the arm behind
    # Torque panel: the y range leaves room above the data for the 7-entry legend.
    torque = {k: v for e in views["joint torques (N·m)"]["_all"].values() for k, v in e.items()}
    lo, hi = np.ravel(torque["ScalarAxis:range"])
    data = rb["/plots/torque"]["Scalars:scalars"]
    assert hi > data.max() + 0.5 * (data.max() - data.min()) and lo < data.min()


def test_offset_mesh_is_drawn_at_its_asset_coordinates(tmp_path):
    # MuJoCo re-centres mesh vertices and moves the offset into the geom pose:
    # vertices + geom pose must give back the asset's coordinates in the body.
    xml = """
    <mujoco><asset><mesh name="m" vertex="1 2 3  1.2 2 3  1 2.1 3  1 2 3.3"/></asset>
      <worldbody><body name="b" pos="0.1 0 0.5"><joint name="j" type="hinge" axis="0 0 1"/>
        <geom name="g" type="mesh" mesh="m"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    log_df = pd.DataFrame({"t": [0.0, 0.02, 0.04], "q0": [0.0, 0.5 * np.pi, np.pi]})
    rb = read_back(record_rollout(tmp_path / "mesh.rrd", log_df, model, rate_hz=RATE, blueprint=False))
    assert rb["_blueprint"] == 0
    geom = rb["/world/bodies/b/g"]["static"]
    V = geom["Mesh3D:vertex_positions"][0]
    body = rb["/world/bodies/b"]
    asset = np.array([[1, 2, 3], [1.2, 2, 3], [1, 2.1, 3], [1, 2, 3.3]])
    for frame, angle in enumerate([0.0, 0.5 * np.pi, np.pi]):
        world = body["Transform3D:translation"][frame] + (_matrix_xyzw(body["Transform3D:quaternion"][frame])
                                                        @ (geom["Transform3D:translation"][0, 0]
                                                           + V @ _matrix_xyzw(geom["Transform3D:quaternion"][0, 0]).T).T).T
        c, s = np.cos(angle), np.sin(angle)
        expected = np.array([0.1, 0.0, 0.5]) + asset @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        np.testing.assert_allclose(world, expected, atol=1e-5)


def test_bad_input_is_named(tmp_path):
    model = mujoco.MjModel.from_xml_string(_SMALL_XML)
    with pytest.raises(InputError, match="joint-position columns"):
        record_rollout(tmp_path / "x.rrd", pd.DataFrame({"t": [0.0, 1.0]}), model)
    with pytest.raises(InputError, match="rate_hz"):
        record_rollout(tmp_path / "x.rrd", pd.DataFrame({"t": [0.0, 1.0], "q0": [0, 0]}), model, rate_hz=0.0)
    with pytest.raises(InputError, match="at least 7 hinge/slide joints"):
        record_rollout(tmp_path / "x.rrd", _synthetic_log(7, n=10), model)
    assert not (tmp_path / "x.rrd").exists()


def test_frame_indices_pick_the_first_row_at_or_after_each_frame():
    t = np.arange(0, 1.0005, 0.001)
    idx = frame_indices(t, 50.0)
    np.testing.assert_allclose(t[idx], np.arange(0, 1.0001, 0.02), atol=1e-12)
    idx = frame_indices(np.array([0.0, 0.013, 0.05, 0.051]), 50.0)
    assert idx.tolist() == [0, 2, 3]


def _matrix_xyzw(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def test_no_component_is_both_static_and_temporal(recorded):
    """The viewer shows a static component instead of any temporal one: a static default would hide the data."""
    clashes = {ent: sorted(set(v["static"]) & (set(v) - {"static", "sim_time"}))
               for ent, v in recorded["rb"].items() if isinstance(v, dict) and v.get("sim_time") is not None}
    assert {e: c for e, c in clashes.items() if c} == {}
    assert "Ellipsoids3D:half_sizes" not in recorded["rb"]["/world/stiffness"]["static"]
    assert "Points3D:positions" not in recorded["rb"]["/world/liquid/stream"]["static"]


def test_two_recordings_of_one_rollout_agree_but_for_their_timings(recorded, tmp_path):
    """untimed_read_back drops what two recordings of the same rollout may differ in (the start time, the
    outcome's timing rows) and nothing else: same_read_back then finds a re-recording with other timings
    equal, and one with another outcome field or one log sample changed different."""
    from vicdmp.report.recording import same_read_back, untimed_read_back

    log_df, model = recorded["log"], recorded["model"]
    first = record_rollout(tmp_path / "first.rrd", log_df, model, stream=recorded["parcels"], rate_hz=RATE,
                           outcome=dict(recorded["outcome"], wall_time_s=0.31, cpu_time_s=0.3, step_cost_s=3e-5),
                           recording_name="synthetic")
    outcome = dict(recorded["outcome"], wall_time_s=0.25, cpu_time_s=0.24, step_cost_s=2e-5)
    again = record_rollout(tmp_path / "again.rrd", log_df, model, outcome=outcome, stream=recorded["parcels"],
                           rate_hz=RATE, recording_name="synthetic")
    base = untimed_read_back(first)
    assert "RecordingInfo:start_time" not in base["/__properties"]["static"]
    assert not any("wall_time_s" in text for text in base["/outcome"]["TextDocument:text"])
    other_timings = untimed_read_back(again)
    assert same_read_back(base, other_timings)
    raw = read_back(again)
    assert any("| wall_time_s | 0.25 |" in text for text in raw["/outcome"]["TextDocument:text"])
    assert not same_read_back(read_back(first), raw)

    flipped = record_rollout(tmp_path / "flipped.rrd", log_df, model, stream=recorded["parcels"], rate_hz=RATE,
                             outcome=dict(outcome, success=not outcome.get("success")), recording_name="synthetic")
    assert not same_read_back(base, untimed_read_back(flipped))
    moved = log_df.copy()
    moved.loc[len(moved) // 2, "tau3"] += 1e-3  # a recorded frame's sample (the middle row is a 50-Hz frame)
    assert frame_indices(log_df["t"].to_numpy(), RATE).tolist().count(len(moved) // 2) == 1
    changed = record_rollout(tmp_path / "changed.rrd", moved, model, outcome=outcome, stream=recorded["parcels"],
                             rate_hz=RATE, recording_name="synthetic")
    assert not same_read_back(base, untimed_read_back(changed))
