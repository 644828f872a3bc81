"""The study's design: every named choice of it, in one place.

Which pipelines and variants (``STUDY_CHOICES`` and the sets drawn from it), which paths (the named presets
of ``delta-study sweep --preset NAME``, the paper's path and cycle), which comparisons (the paper's own,
simplified against the typical model: ``PAPER_COMPARISON``; the convergence, bench and map choices; the
choices each claim of the report is about). The modules that run them (sweep, paper_path, convergence,
maps, bench, report) take these as their defaults and hold no choice of their own. Not an input of a case
(a case is its pipeline, variant, path, robot and payload), so editing a choice keeps every cached case.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from study.experiments.cases import MAX_CASES, Case, PipelineChoice, build_cases, line_paths
from study.errors import StudyError
from study.delta.trajectory import PathSpec

#: Every pipeline and variant of the study: the reference, the simplified model (default and the
#: diagnostic variants, among them the candidate root cause: a flipped heading column of the Jacobian under
#: the paper's direct approach), the typical model in Exudyn with and without rods, and MuJoCo.
STUDY_CHOICES = (
    "loop-closure",
    "simplified",
    "simplified:flarm=azimuth,solver=lstsq",
    "simplified:position=integrate,solver=lu",
    "simplified:orientation=euler313,solver=lstsq",
    "simplified:position=integrate,jacobian=heading-sign,solver=lu",
    "exudyn",
    "exudyn:rods=false",
    "exudyn:velocity=raw",
    "mujoco",
)

#: The costly diagnostic variants (least squares on a rank-deficient system, the integrator's raw rates,
#: the typical model without rods) run on the 15 deg grid of every elevation; the others also on the 5 deg
#: grid at elevation 45 (the report's time budget: the azimuth variant alone was 239 s of worker time).
DIAGNOSTIC_CHOICES = ("simplified:flarm=azimuth,solver=lstsq", "simplified:orientation=euler313,solver=lstsq",
                      "exudyn:rods=false", "exudyn:velocity=raw")
#: The costliest of them (Gauss-Newton on an inconsistent system, 7-23 iterations a sample; least squares on
#: the 3-1-3 singularity; Exudyn's raw integrator: together over half of the report sweep's pipeline CPU on the
#: 15 deg grid), on a 45 deg grid of every elevation: the paper's direction (plan 45, elevation 45) stays in it.
COSTLY_DIAGNOSTICS = ("simplified:flarm=azimuth,solver=lstsq", "simplified:orientation=euler313,solver=lstsq",
                      "exudyn:velocity=raw")
DEFAULT_CHOICES = tuple(c for c in STUDY_CHOICES if c not in DIAGNOSTIC_CHOICES)
#: The defaults also on the 5 deg grid at elevation 45, where the simplified variants' deviation is drawn
#: against the plan angle; Exudyn (exact to 1e-10 rad/s on every line, 0.9 ms a sample) only on the 15 deg
#: grid.
FINE_GRID_CHOICES = tuple(c for c in DEFAULT_CHOICES if c != "exudyn")

#: The sweep command's default grid when no preset is given (deg).
DEFAULT_PLANS = "0:355:5"
DEFAULT_ELEVATIONS = "45"


def _degrees(start: int, stop: int, step: int) -> tuple[float, ...]:
    return tuple(float(p) for p in range(start, stop, step))


@dataclass(frozen=True)
class Block:
    """Every choice on every path and payload of the block."""

    paths: tuple[PathSpec, ...]
    choices: tuple[str, ...] = STUDY_CHOICES
    payloads: tuple[float, ...] = (0.0,)


@dataclass(frozen=True)
class Preset:
    """A named set of blocks of cases."""

    name: str
    blocks: tuple[Block, ...]
    note: str = ""

    def cases(self, robot: str = "", max_cases: int = MAX_CASES) -> list[Case]:
        out: list[Case] = []
        for block in self.blocks:
            choices = [PipelineChoice.parse(c) for c in block.choices]
            out += build_cases(choices, list(dict.fromkeys(block.paths)), (robot,), block.payloads,
                               max_cases=max_cases)
        cases = list(dict.fromkeys(out))
        if len(cases) > max_cases:
            raise StudyError(f"preset {self.name!r} has {len(cases)} cases, more than the limit {max_cases}")
        return cases


def preset_cases(name: str, robots, max_cases: int = MAX_CASES) -> list[Case]:
    """The cases of preset ``name`` on each of ``robots`` (names)."""
    return [c for robot in robots for c in PRESETS[name].cases(robot, max_cases=max_cases)]


#: The rest-to-rest line of the acceleration study: 0.2 m in 0.25 s, cycloidal.
REST_TO_REST = dict(law="cycloidal", distance=0.2, duration=0.25)
#: The pick-and-place test cycle (25 mm up, 305 mm across, 25 mm down and back) in 0.5 s from home:
#: peak acceleration 76 m/s^2 (0.25 s would ask 303 m/s^2, beyond a real Delta of this size).
CYCLE = dict(kind="cycle", law="cycloidal", duration=0.5)
#: The acceleration study: each pipeline's default on rest-to-rest motions (the diagnostic
#: variants tell their story on the paper's constant-speed lines).
MOTION_CHOICES = ("loop-closure", "simplified", "exudyn", "mujoco")
#: The torque study: the torque pipelines with and without a 2 kg payload; MuJoCo's tracking
#: simulation runs on the paper step's cycle only (results/paper/cycle_samples.csv).
TORQUE_CHOICES = ("loop-closure", "simplified", "simplified:rod_mass=ignored", "exudyn",
                  "mujoco:drive=arms,method=projected", "lumped-mass", "lumped-mass:split=two-thirds")
PAYLOADS = (0.0, 2.0)
#: The forward-dynamics study: every engine driven by the reference torques along the path's law (the
#: reference's own forward dynamics, Pinocchio, MuJoCo's arm-actuated robot, Exudyn's typical model with
#: its rods, the paper's simplified model reduced to its arm angles), and Pinocchio's inverse dynamics, a
#: fourth formulation of the torques.
FORWARD_CHOICES = ("loop-closure:mode=forward", "pinocchio", "pinocchio:mode=forward",
                   "mujoco:mode=forward,drive=arms", "exudyn:mode=forward", "simplified:mode=forward")

PRESETS = {
    "report": Preset("report", (
        Block(tuple(line_paths(list(_degrees(0, 360, 5)), [45.0])), FINE_GRID_CHOICES),
        Block(tuple(line_paths(list(_degrees(0, 360, 15)), [0.0, 20.0, 45.0, 70.0])), DEFAULT_CHOICES),
        Block(tuple(line_paths(list(_degrees(0, 360, 15)), [0.0, 20.0, 45.0, 70.0])),
              tuple(c for c in DIAGNOSTIC_CHOICES if c not in COSTLY_DIAGNOSTICS)),
        Block(tuple(line_paths(list(_degrees(0, 360, 45)), [0.0, 20.0, 45.0, 70.0])), COSTLY_DIAGNOSTICS),
        Block((*line_paths(list(_degrees(0, 360, 15)), [45.0], **REST_TO_REST),
               *(PathSpec(plan=p, **CYCLE) for p in _degrees(0, 360, 30))), MOTION_CHOICES),
        Block((*line_paths(list(_degrees(0, 360, 30)), [45.0], **REST_TO_REST),
               *(PathSpec(plan=p, **CYCLE) for p in _degrees(0, 360, 30))), TORQUE_CHOICES, PAYLOADS),
    ), note="every study choice on constant-speed lines from home, plan 0..345 every 15 deg at elevations 0, "
            "20, 45, 70 (the costly diagnostics every 45 deg), and the defaults but Exudyn also "
            "plan 0..355 every 5 deg at elevation 45; each pipeline's default on cycloidal "
            "rest-to-rest lines of 0.2 m in 0.25 s at elevation 45 every 15 deg and on the pick-and-place cycle "
            "in 0.5 s in 12 traverse directions; the torque pipelines on cycloidal lines and cycles every 30 "
            "deg with payloads 0 and 2 kg"),
    "baseline": Preset("baseline", (
        Block(tuple(line_paths(list(_degrees(0, 360, 30)), [45.0])),
              tuple(c for c in STUDY_CHOICES if c not in COSTLY_DIAGNOSTICS)),
        # the costly diagnostics (83 % of the regression's CPU on the 30 deg lines) every 90 deg
        Block(tuple(line_paths(list(_degrees(0, 360, 90)), [45.0])), COSTLY_DIAGNOSTICS),
        Block((*line_paths(list(_degrees(0, 360, 90)), [45.0], **REST_TO_REST), PathSpec(plan=45.0, **CYCLE)),
              tuple(c for c in STUDY_CHOICES if c not in COSTLY_DIAGNOSTICS)),
        Block((*line_paths([45.0], [45.0], **REST_TO_REST), PathSpec(plan=45.0, **CYCLE)), TORQUE_CHOICES,
              PAYLOADS),
        Block((*line_paths([45.0], [45.0], **REST_TO_REST), PathSpec(plan=45.0, **CYCLE)), FORWARD_CHOICES),
    ), note="the CI regression: constant lines plan 0..330 every 30 deg at elevation 45 (the costly diagnostics "
            "every 90 deg), cycloidal lines every 90 deg and one cycle for every choice but the costly "
            "diagnostics, the torque pipelines with payloads 0 and 2 kg, and the forward-dynamics choices on "
            "one cycloidal line and the cycle"),
}




#: The paper's path through every study choice (``delta-study paper``), and on it only: the paper's own
#: 3-1-3 platform angles solved as MATLAB's linsolve would (unguarded LU), for its Figure 5. Not swept:
#: where its first exact zero pivot falls (and the numbers turn NaN) depends on rounding, so its metrics
#: are not reproducible across machines. And the candidate root cause under Newton (the paper's direct
#: approach replaced by Newton): its prediction is that Newton diverges (refused under LU), recorded in
#: status.csv.
#: The paper's literal combination: its 3-1-3 platform angles solved by linsolve with the velocities
#: integrated (its direct approach, no position correction); on the paper's path only, for the same reason.
PAPER_LITERAL = "simplified:orientation=euler313,position=integrate,solver=linsolve"
PAPER_PATH_CHOICES = (*STUDY_CHOICES, "simplified:orientation=euler313,solver=linsolve",
                      "simplified:jacobian=heading-sign,solver=lu", PAPER_LITERAL)
#: The platform parameterizations whose Jacobian pattern Figure 4 draws: name -> simplified variant.
SPARSITY_VARIANTS = {"hybrid": {}, "euler313": {"orientation": "euler313", "solver": "lu"}}
#: The pick-and-place cycle the report draws through every pipeline (Figure 9 and the torque figure).
CYCLE_PATH = PathSpec(kind="cycle", law="cycloidal", plan=45.0, duration=0.5)
CYCLE_CHOICES = (*STUDY_CHOICES, "simplified:rod_mass=ignored", "mujoco:drive=arms,method=projected",
                 "mujoco:drive=arms", "lumped-mass", "lumped-mass:split=two-thirds")

#: Convergence with dt on the paper's path (Figure 7): the paper's direct approach, Exudyn's raw and
#: projected velocities.
CONVERGENCE_CHOICES = ("simplified:position=integrate,solver=lu", "exudyn:velocity=raw", "exudyn")
CONVERGENCE_DTS = (5e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)  # s: trajectory sample interval (each divides the 0.25 s path)
#: MuJoCo's native stepping against its own timestep inside the 1 ms sample (divisors of it), s.
MUJOCO_TIMESTEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
MUJOCO_TIMESTEP_VARIANT = {"method": "native"}
#: The forward study's error against the step (``delta-study forward``): the steps of each engine with a
#: step option (s), on the cycle's 1 ms samples (every sample interval takes an even number of steps, so
#: 5e-4 s is the coarsest); three for Exudyn (~1.2 ms of CPU per generalized-alpha step) and the simplified
#: model (~0.6 ms per RK4 step, Newton on its 63 rows at every stage) keep the study within its time budget.
FORWARD_STEPS = {"loop-closure": (5e-4, 2.5e-4, 1.25e-4, 6.25e-5), "pinocchio": (5e-4, 2.5e-4, 1.25e-4, 6.25e-5),
                 "mujoco": (5e-4, 2.5e-4, 1.25e-4, 6.25e-5), "exudyn": (5e-4, 2.5e-4, 1.25e-4),
                 "simplified": (5e-4, 2.5e-4, 1.25e-4)}
#: The free swing of the energy check: zero torques from rest at home for this long (s); from home the
#: robot falls to its stretched boundary (an arm aligned with its forearms) at about 0.34 s.
FREE_SWING_SECONDS = 0.3

#: The variant of the simplified model the deviation maps draw (a diagnostic: it states no accuracy).
DEVIATION_PIPELINE = "simplified"
DEVIATION_VARIANT = {"flarm": "azimuth", "solver": "lstsq"}

#: The topology comparisons of the cost claim: each engine's typical model (its default, with rod bodies)
#: against the same engine without them.
COST_TOPOLOGIES = {"exudyn": "exudyn:rods=false", "mujoco": "mujoco:rods=false"}
#: The bench: besides every pipeline's default, those topologies, and the simplified model with each of
#: its exact solvers.
BENCH_TOPOLOGIES = tuple(COST_TOPOLOGIES.values())
BENCH_SOLVERS = {"simplified": ("solver", ("lu", "block"))}


@dataclass(frozen=True)
class PairComparison:
    """Every variant of one pipeline (``subject``) against one fixed choice (``against``) on each path
    both ran: per chain, max |theta_a - theta_b| and |omega_a - omega_b|."""

    subject: str
    against: PipelineChoice = field(default_factory=lambda: PipelineChoice("exudyn"))


#: The paper's own comparison (its Figures 6-7, as numbers): every simplified variant against the typical
#: model proper, with rods and velocities projected (Exudyn's default).
PAPER_COMPARISON = PairComparison("simplified", PipelineChoice("exudyn"))

#: The study choices the report's claims are about (resolved to their exact variants when rows are
#: selected; the claims' rules and thresholds stay with the claims).
STATED_MODEL = "simplified"
HEADING_HYPOTHESIS = "simplified:flarm=azimuth,solver=lstsq"
TYPICAL = "exudyn"
TYPICAL_RAW = "exudyn:velocity=raw"
DIRECT_APPROACH = "simplified:position=integrate,solver=lu"
CANDIDATE = "simplified:position=integrate,jacobian=heading-sign,solver=lu"
CANDIDATE_NEWTON = "simplified:jacobian=heading-sign,solver=lu"
#: The study choices counted in Table 1.
TABLE1_CHOICES = ("simplified", "simplified:orientation=euler313,solver=lstsq", "exudyn", "exudyn:rods=false",
                  "mujoco")

#: The design and control study (``delta-study design``: ``study.experiments.design_study``, results/design/):
#: what each torque model says the motors must give over the pick-and-place cycle (``CYCLE_PATH``), how that
#: moves with the masses of ``[inertia]``, and how a computed-torque controller built on each model tracks
#: the cycle. Robots of the sizing and of the mass sweep: the D3S-800 (every mass assumed) and the RL5-1450
#: (masses from its public data set).
DESIGN_ROBOTS = ("d3s800", "rl5_1450")
#: The torque models sized against the reference (labels of ``study.experiments.sizing.MODELS``; the
#: reference first).
DESIGN_SIZING_MODELS = ("reference", "simplified:rod_mass=lumped", "simplified:rod_mass=ignored",
                        "lumped-mass:split=half", "lumped-mass:split=two-thirds")
#: Each mass of ``[inertia]`` scaled by each factor, one at a time (the nominal robot is the 1x row).
DESIGN_MASS_FACTORS = (0.5, 2.0)
#: Payloads as fractions of the robot's rated payload (``sizing.RATED_PAYLOAD``; 0 is the nominal row).
DESIGN_PAYLOAD_FRACTIONS = (0.5, 1.0)
#: Controller models whose computed-torque tracking (masses right) is measured over the mass sweep, per
#: robot. Cut to keep the step within a minute of CPU: each closed-loop run of the cycle costs 0.6 to 3 s,
#: and the sweep has 13 robots-with-masses on the D3S-800. The lumped-mass model is the industry's
#: computed-torque model and the cheapest to run; the simplified model with rods lumped is the reference's
#: mass model (its tracking is the reference's, measured in the tracking table), with rods ignored it is
#: measured at the nominal masses only. The RL5-1450 carries torque errors only.
DESIGN_SENSITIVITY_TRACKING = {"d3s800": ("lumped-mass:split=half",), "rl5_1450": ()}
#: The robot whose control is studied: the paper's.
DESIGN_TRACKING_ROBOT = "d3s800"
#: Controller models of the tracking table (``study.experiments.control.MODELS``): the exact model, the
#: simplified model both ways, the lumped-mass model both ways and PD only. Gravity compensation alone is
#: left out (cost): it tracked the cycle like PD only (5.24 against 5.25 mm max, both plants, in a full run).
DESIGN_TRACKING_MODELS = ("reference", "simplified:rod_mass=lumped", "simplified:rod_mass=ignored",
                          "lumped-mass:split=half", "lumped-mass:split=two-thirds", "none")
#: Plants of the tracking table: the reference forward dynamics and Pinocchio's constrained dynamics.
DESIGN_PLANTS = ("reference", "pinocchio")
#: The mass cases each plant runs (``right``, ``off``; a plant not named runs both): Pinocchio, the second
#: plant, runs the masses-off case of every model only (the case the report's answer quotes). Cut for cost:
#: the full grid on both plants measured 59 to 66 s of CPU for the whole step on this machine, and the
#: plants agreed to 1.5e-10 relative with the masses right as with them off.
DESIGN_PLANT_MASSES = {"pinocchio": ("off",)}
#: The controller's masses off: every mass of ``[inertia]`` raised by this fraction in the controller's
#: robot (the plant keeps the robot file's masses).
DESIGN_MASS_ERROR = 0.2
#: The control law of the tracking table (at ``control.ControlOptions``' default bandwidth and rate).
DESIGN_LAW = "computed-torque"
#: The pick and place points of the cycle: the ends of its segments 3 and 6 (1-based), the two moves down
#: that end at rest on the place point (across) and on the pick point (home).
PICK_PLACE_SEGMENTS = (3, 6)
