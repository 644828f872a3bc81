"""The committed MuJoCo model (models/mujoco/), tested the way mujoco_menagerie tests its models: it compiles,
it steps under small random control noise without a single MuJoCo warning, and its keyframe is a
consistent pose of the closed chains; and the committed files are what the generator writes."""

import mujoco
import numpy as np
import pytest

from study.delta.dynamics import reference_torques
from study.pipelines.mujoco import mjcf

SCENE = mjcf.MUJOCO_MODELS / mjcf.SCENE_FILE

#: Connect residual at the keyframe (m): the keyframe is qpos0, where MuJoCo places each connect's second
#: anchor on the first, so only the roundoff of the 15-digit numbers remains (measured 1e-16 m).
KEYFRAME_GAP = 1e-12


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    return model, mujoco.MjData(model)


def test_committed_files_are_what_the_generator_writes(robot):
    # The TOML is the single source of truth: regenerate with `python -m study.pipelines.mujoco.mjcf`.
    for name, text in mjcf.model_files(robot).items():
        assert (mjcf.MUJOCO_MODELS / name).read_text() == text, f"{name} is stale"


def test_scene_compiles_with_the_arm_actuated_robot(scene):
    model, _ = scene
    assert [model.actuator(i).name for i in range(model.nu)] == ["arm1", "arm2", "arm3"]
    assert model.nkey == 1 and model.key("home").id == 0
    assert model.jnt_type[model.joint("platform").id] == mujoco.mjtJoint.mjJNT_FREE
    assert model.opt.gravity[2] < 0


def test_home_keyframe_satisfies_the_loop_constraints(scene):
    model, data = scene
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert data.nefc == 3 * model.neq == 36 and data.ncon == 0
    assert np.max(np.abs(data.efc_pos)) < KEYFRAME_GAP


def test_home_servo_setpoints_hold_the_static_torques(robot, scene):
    """At the keyframe at rest, MuJoCo's inverse dynamics (constraints off, reactions projected out by
    least squares on efc_J) must need exactly the closed-form static torques of study.delta.dynamics, which the
    keyframe's servo setpoints supply (kp ctrl). Roundoff level: 1e-9 N m on torques of ~4 N m."""
    model, data = scene
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    J = data.efc_J.reshape(data.nefc, model.nv).copy()
    arm = np.array([model.joint(f"arm{i}").dofadr[0] for i in (1, 2, 3)])
    dep = np.setdiff1d(np.arange(model.nv), arm)
    data.qacc[:] = 0.0
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    try:
        mujoco.mj_inverse(model, data)
    finally:
        model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    Q = data.qfrc_inverse.copy()
    lam = np.linalg.lstsq(J[:, dep].T, Q[dep], rcond=None)[0]
    tau = Q[arm] - J[:, arm].T @ lam
    zero = np.zeros((1, 3))
    static = reference_torques(robot, robot.home[None], zero, zero, zero, zero, zero).tau[0]
    assert np.allclose(tau, static, rtol=0, atol=1e-9)
    servo = model.actuator_gainprm[:3, 0] * data.ctrl[:3]
    assert np.allclose(servo, static, rtol=0, atol=1e-9)


def test_steps_one_second_under_control_noise_without_warnings(scene):
    """Menagerie's test: 1 s of simulation with small random control noise (0.01 rad on the servo
    setpoints, seeded) from the keyframe: no MuJoCo warning, a finite state, the loops still closed
    (soft connects: the gap stays at the 1e-7 m scale of the solref; 1e-5 m bounds it)."""
    model, data = scene
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(15)
    home_ctrl = data.ctrl.copy()
    steps = int(round(1.0 / model.opt.timestep))
    for _ in range(steps):
        data.ctrl[:] = home_ctrl + 0.01 * rng.standard_normal(model.nu)
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning), [mujoco.mjtWarning(i).name for i, w in
                                                      enumerate(data.warning) if w.number]
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert np.max(np.abs(data.efc_pos)) < 1e-5
