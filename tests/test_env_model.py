"""The quadrotor model: loading (C engine, MJX, package data), physics sanity."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import zipfile

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import fars_jax
from fars_jax.env import quadrotor as quad

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_xml_loads_in_mujoco_and_mjx():
    m = mujoco.MjModel.from_xml_path(str(quad.asset_path()))
    assert (m.nu, m.na, m.nmocap, m.nq, m.nv) == (4, 4, 8, 7, 6)
    mx = mjx.put_model(m)
    d = jax.jit(mjx.forward)(mx, mjx.make_data(mx))
    assert d.qpos.shape == (7,)
    # collision filtering: only drone-vs-world pairs (2 drone geoms x (floor + 32 bars))
    assert d._impl.contact.dist.shape[0] <= 2 * (2 + 32)
    drone = set(quad.geom_ids(m, quad.DRONE_COLLISION_GEOMS).tolist())
    geoms = np.asarray(d._impl.contact.geom)
    assert all((g0 in drone) != (g1 in drone) for g0, g1 in geoms)


def test_asset_is_package_data_inside_fars_jax():
    path = quad.asset_path()
    pkg = pathlib.Path(fars_jax.__file__).parent
    assert path.is_file()
    assert path.is_relative_to(pkg), (path, pkg)  # not resolved: inside the package
    text = (REPO / "pyproject.toml").read_text()
    assert 'fars_jax = ["assets/*.xml"]' in text


@pytest.mark.slow
def test_non_editable_wheel_ships_the_asset(tmp_path):
    """Builds a wheel from a copy of the tree, unpacks it and loads the model from it
    in a fresh interpreter run outside the repository. Skips when the build backend
    cannot be fetched (offline)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "fars_jax", src / "fars_jax", symlinks=True, ignore=ignore)
    shutil.copytree(REPO / "assets", src / "assets", ignore=ignore)
    dist = tmp_path / "dist"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), "."],
        cwd=src,
        capture_output=True,
        text=True,
        timeout=180,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {proc.stderr[-300:]}")
    (whl,) = dist.glob("*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(whl) as z:
        assert "fars_jax/assets/quadrotor.xml" in z.namelist()
        z.extractall(site)
    code = (
        "import mujoco, fars_jax.env.quadrotor as q; p = q.asset_path(); "
        f"assert str(p).startswith({str(site)!r}), p; "
        "m = mujoco.MjModel.from_xml_path(str(p)); print(m.nu)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "JAX_PLATFORMS": "cpu", "PATH": "/usr/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-1000:]
    assert out.stdout.strip().endswith("4")


def test_gate_opening_follows_scenario():
    for diameter in (0.60, 0.45):
        m = quad.build_model(diameter)
        r = quad.DroneParams().gate_frame_radius
        for side in ("top", "bottom", "left", "right"):
            i = quad.geom_ids(m, (f"gate3_{side}",))[0]
            # bar centre line at +-(D/2 + r): the inner edge of the frame is at D/2
            centre_offset = np.abs(m.geom_pos[i]).max()
            np.testing.assert_allclose(centre_offset - r, diameter / 2, atol=1e-9)
            assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 1


def test_drone_footprint():
    m = quad.build_model()
    ids = quad.geom_ids(m, quad.DRONE_COLLISION_GEOMS)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ext = []
    for i in ids:
        assert m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert m.geom_contype[i] == 1 and m.geom_conaffinity[i] == 0
        r, half = m.geom_size[i][:2]
        axis = d.geom_xmat[i].reshape(3, 3)[:, 2]
        ends = d.geom_xpos[i] + np.outer([-half, half], axis) - d.xpos[1]
        ext.append(np.abs(ends).max(axis=0) + r)
    ext = np.max(ext, axis=0)
    np.testing.assert_allclose(2 * ext, [0.325, 0.325, 0.08], atol=1e-6)


def test_thrust_mapping_and_params():
    p = quad.DroneParams()
    assert 3.5 <= p.thrust_to_weight <= 6.0
    a = jnp.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    u = quad.action_to_ctrl(a, p.hover_ctrl, "hover")
    np.testing.assert_allclose(
        np.asarray(u)[[0, 2, 4]], [0, p.hover_ctrl, 1], atol=1e-7
    )
    assert np.all(np.diff(np.asarray(u)) > 0)
    u = quad.action_to_ctrl(a, p.hover_ctrl, "affine")
    np.testing.assert_allclose(u, (a + 1) / 2, atol=1e-7)
    np.testing.assert_allclose(
        quad.action_to_ctrl(
            jnp.array(quad.hover_action(p.hover_ctrl, "affine")), p.hover_ctrl, "affine"
        ),
        p.hover_ctrl,
        atol=1e-6,
    )
    with pytest.raises(ValueError, match="hover"):
        quad.action_to_ctrl(a, p.hover_ctrl, "bogus")


def _air_state(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    d.qpos[:3] = [0.3, -0.2, 1.5]
    d.qpos[3:7] = np.array([0.99, 0.05, -0.08, 0.1]) / np.linalg.norm(
        [0.99, 0.05, -0.08, 0.1]
    )
    d.qvel[:] = [1.0, -0.5, 0.3, 2.0, -1.0, 0.5]
    d.act[:] = [0.2, 0.3, 0.25, 0.4]
    d.ctrl[:] = [0.9, 0.1, 0.5, 0.3]
    return d


def test_mj_step_agrees_with_mjx_step():
    """One mujoco.mj_step (float64) vs one mjx.step (float32) from the same state:
    qpos, qvel and act agree within 1e-5 (absolute)."""
    m = quad.build_model()
    d = _air_state(m)
    mx = mjx.put_model(m)
    dx = mjx.make_data(mx).replace(
        qpos=jnp.asarray(d.qpos, jnp.float32),
        qvel=jnp.asarray(d.qvel, jnp.float32),
        act=jnp.asarray(d.act, jnp.float32),
        ctrl=jnp.asarray(d.ctrl, jnp.float32),
    )
    dx = jax.jit(mjx.step)(mx, dx)
    mujoco.mj_step(m, d)
    np.testing.assert_allclose(dx.qpos, d.qpos, atol=1e-5)
    np.testing.assert_allclose(dx.qvel, d.qvel, atol=1e-5)
    np.testing.assert_allclose(dx.act, d.act, atol=1e-5)


def test_motor_lag_time_constant():
    m = quad.build_model()
    d = mujoco.MjData(m)
    d.qpos[2] = 2.0
    d.ctrl[:] = 1.0
    tau = quad.DroneParams().motor_tau
    for _ in range(round(tau / m.opt.timestep)):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.act, 1 - np.exp(-1), atol=1e-3)  # filterexact


def test_yaw_torque_sign():
    """FL and RR (CW props) above hover, FR and RL below by as much: the body yaws
    CCW (+z), with no net roll, pitch or climb."""
    m = quad.build_model()
    d = mujoco.MjData(m)
    d.qpos[2] = 2.0
    u_h = quad.DroneParams().hover_ctrl
    du = 0.1
    d.ctrl[:] = [u_h + du, u_h - du, u_h - du, u_h + du]  # FL, FR, RL, RR
    d.act[:] = d.ctrl
    for _ in range(20):
        mujoco.mj_step(m, d)
    assert d.qvel[5] > 0.5  # body z rate
    np.testing.assert_allclose(d.qvel[3:5], 0.0, atol=1e-6)
    np.testing.assert_allclose(d.qpos[2], 2.0, atol=1e-6)


def test_hover_command_holds_altitude_for_one_second():
    """The hover action (a = 0 under the default mapping) on all four motors, motors
    already spun up: altitude within 1 cm for 1 s, no drift or rotation."""
    m = quad.build_model()
    d = mujoco.MjData(m)
    d.qpos[:3] = [0.0, 0.0, 1.0]
    p = quad.DroneParams()
    a = jnp.full((4,), quad.hover_action(p.hover_ctrl))
    d.ctrl[:] = np.asarray(quad.action_to_ctrl(a, p.hover_ctrl))
    d.act[:] = d.ctrl
    for _ in range(round(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        assert abs(d.qpos[2] - 1.0) < 0.01
    np.testing.assert_allclose(d.qpos[:2], 0.0, atol=1e-6)
    np.testing.assert_allclose(d.qvel, 0.0, atol=1e-4)
