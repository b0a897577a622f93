"""Typed exceptions of sdlcs_jax: one place, one hierarchy."""


class SDLCSError(Exception):
    """Base class of every error this package raises on purpose."""


class PlanFileError(SDLCSError, ValueError):
    """A plan or report file is malformed; the message names the file and the field."""


class PlanningError(SDLCSError):
    """The planner could not return a valid plan."""


class InfeasibleError(PlanningError):
    """The MIQPCC is infeasible; `diagnosis` lists what the feasibility pre-check found."""

    def __init__(self, message: str, diagnosis: tuple[str, ...] = ()):
        super().__init__(message)
        self.diagnosis = tuple(diagnosis)


class SolverMissingError(PlanningError):
    """The requested solver is not installed; the message says what to install."""


class NoIncumbentError(PlanningError):
    """The solver stopped (time limit) before finding any feasible point."""


class MissingDependencyError(SDLCSError, ImportError):
    """An optional dependency is not installed; the message says what to install."""
