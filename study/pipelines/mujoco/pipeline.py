"""Pipeline ``mujoco``: the Delta robot as MJCF, loops closed by MuJoCo's equality constraints.

The face only: options, variants, the dispatch to the two drives, ``describe``, the stated accuracy and
``SPEC``. The engine lives in ``rig`` (``drive=platform``, the slide-driven kinematic rig) and ``arms``
(``drive=arms``, the robot with its masses, arm-actuated); ``README.md`` next to this file gives the
methods and the measurements.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import replace

import mujoco
import numpy as np

from study.delta.robot import Robot
from study.delta.trajectory import Trajectory
from study.errors import SolverError, VariantError
from study.pipelines.mujoco.arms import _arm_residual, build_arms, run_arms
from study.pipelines.mujoco.forward import run_forward
from study.pipelines.mujoco.options import Options
from study.pipelines.mujoco.rig import build, constraint_residual, run_platform
from study.pipelines.result import PipelineResult
from study.pipelines.spec import MODES, Accuracy, PipelineSpec, Style, mode_quantities, relative

__all__ = ["Options", "VARIANTS", "SPEC", "run", "describe", "stated_accuracy"]

VARIANTS: dict[str, tuple[str, ...]] = {
    # native first: it is the pipeline proper; projected is the labelled exact-kinematics check.
    "method": ("native", "projected"),
    # rods first: the paper's typical model (section 2), and it locks the forearm spins that are
    # otherwise idle degrees of freedom.
    "rods": ("true", "false"),
    # platform first: the slide-driven kinematic rig is the pipeline's kinematic check (gravity off, no
    # masses needed, the committed baseline); arms is the robot with its masses (torques).
    "drive": ("platform", "arms"),
    # inverse first: the motion in, the torques out; forward: drive=arms under the reference torques
    # (``forward``), open loop.
    "mode": MODES,
}


def check_combination(variant) -> None:
    """mode=forward is the arm-actuated robot integrated by MuJoCo: drive=arms, method=native only."""
    if variant.get("mode") == "forward" and (variant.get("drive") != "arms" or variant.get("method") != "native"):
        raise VariantError("mujoco: mode=forward needs drive=arms and method=native (the torque-driven robot "
                           "integrated by MuJoCo)")


def run(robot: Robot, trajectory: Trajectory, variant: dict, options: Options | None = None) -> PipelineResult:
    """Drive the MJCF Delta along ``trajectory`` (``rig.run_platform`` or ``arms.run_arms``).

    Parameters
    ----------
    variant : dict
        Resolved: ``method`` (``native`` | ``projected``), ``rods`` (``true`` | ``false``) and ``drive``
        (``platform`` | ``arms``).
    options : Options, optional
        None: the defaults.
    """
    options = options or Options()
    if trajectory.n < 2:
        raise SolverError("mujoco: the trajectory needs at least two samples (one time step)")
    with mujoco_warnings():
        if variant.get("mode", "inverse") == "forward":
            return run_forward(robot, trajectory, variant, options, stated_accuracy(variant))
        if variant.get("drive", "platform") == "arms":
            return run_arms(robot, trajectory, variant, options)
        return run_platform(robot, trajectory, variant, options)


@contextmanager
def mujoco_warnings():
    """MuJoCo's own warnings as one line: MuJoCo prints each warning (``mju_warning``) to stderr, over 200
    lines for a diverging state; here its user handler collects them instead, and any warning is a
    SolverError naming the first one and their count (the state it warns about is not trusted). The
    previous handler is restored on exit."""
    caught: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: caught.append(" ".join(str(text).split())))
    failure: BaseException | None = None
    try:
        yield caught
    except SolverError as exc:
        failure = exc
    finally:
        mujoco.set_mju_user_warning(previous)
    if caught:
        more = f" (and {len(caught) - 1} more)" if len(caught) > 1 else ""
        raise SolverError(f"mujoco: MuJoCo warning: {caught[0]}{more}") from None
    if failure is not None:
        raise failure


def _has_dof_on_path(model: mujoco.MjModel, body: int) -> bool:
    """True if some joint between ``body`` and the world moves it."""
    while body != 0:
        if model.body_dofnum[body]:
            return True
        body = model.body_parentid[body]
    return False


def describe(robot: Robot, variant: dict) -> dict:
    """Counts read from the compiled model: bodies, joints by kind, connects, nq/nv, and the mobility
    nv - rank(C_q) with C_q = efc_J at qpos0."""
    rods = variant.get("rods", VARIANTS["rods"][0]) == "true"
    if variant.get("drive", VARIANTS["drive"][0]) == "arms":
        arms = build_arms(robot, rods=rods, feedforward=False)
        m = arms.model
        _, C_q = _arm_residual(arms)
    else:
        delta = build(robot, rods=rods)
        m = delta.model
        _, C_q = constraint_residual(delta)
    kinds = {mujoco.mjtJoint.mjJNT_FREE: "free", mujoco.mjtJoint.mjJNT_BALL: "ball",
             mujoco.mjtJoint.mjJNT_SLIDE: "slide", mujoco.mjtJoint.mjJNT_HINGE: "hinge"}
    joints: dict[str, int] = {}
    for kind in m.jnt_type:
        joints[kinds[int(kind)]] = joints.get(kinds[int(kind)], 0) + 1
    constraints: dict[str, int] = {}
    for kind in m.eq_type:
        name = mujoco.mjtEq(int(kind)).name.removeprefix("mjEQ_").lower()
        constraints[name] = constraints.get(name, 0) + 1
    rank = int(np.linalg.matrix_rank(C_q))
    mobility = m.nv - rank
    moving = sum(1 for b in range(1, m.nbody) if _has_dof_on_path(m, b))
    return {"pipeline": "mujoco", "bodies": m.nbody - 1, "moving_bodies": moving, "coordinates": m.nq,
            "nq": m.nq, "nv": m.nv,
            "joints": joints, "constraints": constraints, "constraint_rows": 3 * m.neq,
            "dof": mobility, "redundant": 3 * m.neq - rank,
            "idle_dof": mobility - 3,
            "note": ("bodies exclude the world (the static base is one); dof = nv - rank(efc_J) at qpos0 "
                     "(3 platform translations or arm angles + idle forearm spins); rank from "
                     "numpy.linalg.matrix_rank")}


#: What ``ok`` promises in mode=forward at ``ForwardSettings`` defaults (README.md: measured).
FORWARD_ACCURACY = Accuracy(abs_theta=1e-4, rel_omega=1e-3, rel_alpha=1e-3)


def stated_accuracy(variant) -> Accuracy:
    """What ``status == "ok"`` promises per variant (``Options`` defaults).

    drive=platform: what its indicator checks: soft constraints stepped at 1 ms, qacc
    read out; alpha within 1e-3 of the chain's peak (measured 2e-5 to 8e-5). drive=arms adds tau within
    1e-3 of the chain's peak (measured: projected 4e-12, the tracking simulation 2e-5 to 3e-4 at
    1 ms samples, models/mujoco/README.md).
    """
    options = Options()
    if variant.get("mode") == "forward":
        return FORWARD_ACCURACY
    accuracy = Accuracy(abs_theta=options.abs_theta, rel_omega=options.rel_omega, rel_alpha=options.rel_alpha)
    # the torque reference is the study's mass model with its rods: without them the model is another
    # mechanism, whose torques are reported (their difference is the rods' share) but not promised
    if variant.get("drive", "platform") == "arms" and variant.get("rods", "true") == "true":
        accuracy = replace(accuracy, rel_tau=options.rel_tau)
    return accuracy


SPEC = PipelineSpec(
    name="mujoco", run=run, describe=describe, variants=VARIANTS, label="MuJoCo", colour="tab:green",
    marker="^", styles={"drive=arms": Style("#006d2c", "v"), "drive=arms,method=projected": Style("#98df8a", "o"),
                        "rods=false": Style("#556b2f", "s"), "drive=arms,mode=forward": Style("#32cd32", "P")},
    # projected with the arms driven: theta, omega, alpha are the command's (the reference's), not computed
    from_reference=lambda variant: (("theta", "omega", "alpha") if variant.get("drive") == "arms"
                                    and variant.get("method") == "projected" else ()),
    summary="an MJCF Delta with equality constraints, in MuJoCo",
    # tau: drive=arms only (drive=platform has no masses: its tau stays None, its torque metrics NaN)
    quantities=("theta", "omega", "alpha", "tau"), packages=("mujoco",),
    variant_quantities=mode_quantities(("theta", "omega", "alpha", "tau")), check=check_combination,
    sources=("study/pipelines/mujoco/pipeline.py", "study/pipelines/mujoco/options.py",
             "study/pipelines/mujoco/rig.py", "study/pipelines/mujoco/arms.py", "study/pipelines/mujoco/mjcf.py",
             "study/pipelines/mujoco/forward.py", "study/delta/forward.py", "study/delta/dynamics.py"),
    accuracy=stated_accuracy,
    # a soft-constraint time stepper: errors move with the engine's solver details; 5 % with a floor
    tolerances=lambda variant: relative(5e-2, 1e-7),
    forward_options=Options,
)
