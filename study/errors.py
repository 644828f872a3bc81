"""The study's exceptions. Each carries a one-line message meant for the user; the CLI prints it as
``error: <message>`` and exits non-zero without a traceback."""


class StudyError(Exception):
    """Base class: anything the user can fix or should know about, in one line."""


class ParameterError(StudyError):
    """Robot parameters or command-line values that make no sense (missing key, unit, sign...)."""


class UnreachableError(StudyError):
    """A trajectory that leaves the workspace (or meets a singular pose) of the robot."""


class VariantError(StudyError):
    """An unknown pipeline, or an unknown variant key or value."""


class SolverError(StudyError):
    """A solver that refuses or fails (singular system under LU, no Newton convergence, engine error)."""
