"""The project's exceptions share one base, and every outcome class has one code.

:class:`FlexarmError` is the base of every exception flexarm raises on purpose; each subclass
names its :class:`ErrorCode` in the class attribute ``code``.  The codes are the values of the
PlanTrajectory service's ``error_code`` (constants of the same names in
``flexarm_interfaces/srv/PlanTrajectory.srv``; a test checks they agree) and pick the exit
status of ``flexarm plan``.  Anything else that escapes (a bug) is ``INTERNAL_ERROR``.

Lowest layer of the package: imports nothing from it.  No ROS imports.
"""
from __future__ import annotations

import enum

__all__ = ["ErrorCode", "FlexarmError", "PlanningRequestError", "NoModelError", "BusyError",
           "ConfigurationError", "UnavailableError", "error_code"]


class ErrorCode(enum.IntEnum):
    """Outcome classes of a planning request (``int16 error_code`` of PlanTrajectory)."""

    #: planned (warnings may still say that a fallback answered)
    SUCCESS = 0
    #: the request itself is wrong (method, joint names, states, duration); fix it and retry
    INVALID_REQUEST = 1
    #: method ``bpnn`` was asked of a planner that has no trained model
    NO_MODEL = 2
    #: the planner is at its limit of concurrent searches; retry later or use another method
    BUSY = 3
    #: the planner failed on a valid request (a bug: the message and the log say what)
    INTERNAL_ERROR = 4
    #: the arm or model file cannot be used (start-up or ``flexarm plan --local`` only: a
    #: running node has passed this check)
    CONFIGURATION_ERROR = 5
    #: no planner serves the service, or it did not answer in time (client side only: a
    #: node never answers it)
    UNAVAILABLE = 6


class FlexarmError(Exception):
    """Base of every exception the project raises on purpose; ``code`` classifies it."""

    code: ErrorCode = ErrorCode.INTERNAL_ERROR


class PlanningRequestError(FlexarmError, ValueError):
    """A request that is refused as it stands; the message says what is wrong."""

    code = ErrorCode.INVALID_REQUEST


class NoModelError(PlanningRequestError):
    """Method ``bpnn`` requested of a planner without a model (a request this planner
    refuses, with its own code)."""

    code = ErrorCode.NO_MODEL


class BusyError(FlexarmError):
    """The planner is busy with as many searches as it runs at once."""

    code = ErrorCode.BUSY


class ConfigurationError(FlexarmError, ValueError):
    """An arm file, model file or setting that cannot be used."""

    code = ErrorCode.CONFIGURATION_ERROR


class UnavailableError(FlexarmError):
    """No planner serves the service, or none answered in time."""

    code = ErrorCode.UNAVAILABLE


def error_code(exc: BaseException) -> ErrorCode:
    """The outcome class of ``exc``: its ``code`` for a :class:`FlexarmError`, else
    ``INTERNAL_ERROR`` (an exception nobody raised on purpose)."""
    return exc.code if isinstance(exc, FlexarmError) else ErrorCode.INTERNAL_ERROR
