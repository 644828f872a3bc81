"""Every setting of pipeline ``mujoco`` in one options object (both drives read it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from study.delta.forward import torque_label
from study.pipelines.mujoco.mjcf import ModelSettings


@dataclass(frozen=True)
class ForwardSettings:
    """``mode=forward`` (``study.pipelines.mujoco.forward``; measured numbers in README.md).

    Attributes
    ----------
    step : float
        Longest MuJoCo step (the model's timestep, s) of the open-loop run; each sample interval takes a whole (even, with the
        estimate) number of equal steps, ending on the law's breaks, and the connects' timeconst scales
        with it. 2.5e-4 s: 9.7e-6 rad on the 0.5 s cycle (second order: 2.4e-6 at 1.25e-4 s), README.md.
    estimate : bool
        Run the step-halving estimate (a second run at twice the timestep).
    order : float
        The convergence order p assumed by the estimate |y_h - y_2h| / (2^p - 1): measured second order
        (the torque linear over each step, the soft connects), README.md.
    gap_limit : float
        Largest connect gap (m) along the run for status ``ok``.
    torque : callable or None
        tau(t) for an array of times -> (m, 3) N m with ``breaks`` (``study.delta.forward.TableTorque`` of a
        torque file); None: the reference torques along the path's law.
    """

    step: float = 2.5e-4
    estimate: bool = True
    order: float = 2.0
    gap_limit: float = 1e-6
    torque: object = None


@dataclass(frozen=True)
class Options:
    """Every setting of the pipeline (written into ``PipelineResult.options``).

    Attributes
    ----------
    max_timestep : float
        Longest MuJoCo step (s): each trajectory sample interval dt is split into
        substeps = ceil(dt / max_timestep) equal steps (native method).
    timeconst_steps : float
        Connect softness: solref timeconst = timeconst_steps * timestep (MuJoCo's floor is 2; 4 is the
        measured best, see ``ModelSettings.solref``); the dampratio is kept from ``model.solref``.
    model : ModelSettings
        Solver, softness and inertia written into the MJCF (``timestep`` and the solref timeconst there
        are replaced from the two settings above).
    assembly_tolerance : float
        Gauss-Newton stops when the largest |efc_pos| is below this (m): the initial state of
        ``native`` and every sample of ``projected``.
    assembly_max_iterations : int
        SolverError beyond this many Gauss-Newton iterations.
    rank_tolerance : float
        Singular values of the dependent Jacobian below rank_tolerance * s_max count as zero (rank, and
        the least-squares cut-off; also in the accuracy indicator).
    abs_theta : float
        The promise of ``status == "ok"`` for theta (rad): the acceptance threshold 1e-5 rad.
    rel_omega : float
        The promise for omega, as a fraction of the chain's peak |omega| (1e-3).
    rel_alpha : float
        The promise for alpha, as a fraction of the chain's peak |alpha| (1e-3), checked by the
        indicator's acceleration system (``rig._Indicator``) and, with the arms driven, against the command.
    platform_accuracy : float
        drive=arms: largest distance (m) of the assembled platform from the path's P at any sample before
        the status is ``inaccurate`` (a pose in another assembly mode, or not converged; measured 1-2e-12 m
        on the study's paths, so 1e-9 leaves the amplification of a cond of several hundred).
    approach_step : float
        Longest platform step (m) of the continuation from home to the path's start (``rig.approach``).
    approach_angle_step : float
        drive=arms: largest arm-angle step (rad) of the continuation from home to the start's angles.
    rel_tau : float
        drive=arms: the promise for tau, as a fraction of the chain's peak |tau| (1e-3).
    tracking_kp, tracking_kv : float
        drive=arms, method=native: the servo correcting the tracking simulation (N m/rad, N m s/rad). The
        feed-forward carries the motion; the servo only holds the soft-constraint drift, so it is weak:
        its torque is part of tau (measured: stiffer servos fight the linearly interpolated setpoint and
        add to the torque error, models/mujoco/README.md).
    inverse_residual_tolerance : float
        drive=arms: largest share of the motion's generalized force the reactions may leave unexplained
        (``inverse_torques``; measured 5e-14 with rods, 5e-12 without) before the status is ``inaccurate``.
    forward : ForwardSettings
        ``mode=forward`` only: its timestep, estimate and gap limit.
    """

    max_timestep: float = 1e-3
    timeconst_steps: float = 4.0
    model: ModelSettings = field(default_factory=ModelSettings)
    assembly_tolerance: float = 1e-12
    assembly_max_iterations: int = 20
    rank_tolerance: float = 1e-9
    abs_theta: float = 1e-5
    rel_omega: float = 1e-3
    rel_alpha: float = 1e-3
    platform_accuracy: float = 1e-9
    approach_step: float = 0.02
    approach_angle_step: float = 0.05
    rel_tau: float = 1e-3
    tracking_kp: float = 50.0
    tracking_kv: float = 1.0
    inverse_residual_tolerance: float = 1e-9
    forward: ForwardSettings = field(default_factory=ForwardSettings)

    def to_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k not in ("model", "forward")}
        out["model"] = self.model.to_dict()
        out["forward"] = {f: getattr(self.forward, f) for f in self.forward.__dataclass_fields__ if f != "torque"}
        out["forward"]["torque"] = torque_label(self.forward.torque)
        return out
