"""Domain exceptions of formclosure_ros.

Every bad input to the library (a file that is not a mesh, a face index out of
range, a friction coefficient that is not positive, ...) raises
:class:`InvalidInputError` with a one-line message that says what was wrong.
Work that its budget (:class:`~formclosure_ros.common.budget.Budget`) stops
before it has anything to return, such as the clean-up of a mesh of many pieces,
raises :class:`PlanningStopped`; a plan that is stopped returns what it found.
"""


class FormClosureError(Exception):
    """Base class of every exception raised by formclosure_ros."""


class InvalidInputError(FormClosureError, ValueError):
    """An input (mesh, faces, parameters, initial points) is unusable.

    The message is one line, suitable for a CLI's stderr or a service
    response's ``message`` field.
    """


class PlanningStopped(FormClosureError):
    """A request's work stopped by its budget before it had a result: cancelled, or out of time.

    Parameters
    ----------
    message
        One line saying what was stopped, e.g. for a service response's ``message`` field.
    termination
        Why: ``Termination.CANCELLED`` (the cancel flag was set) or ``Termination.TIME_LIMIT``
        (``max_planning_time`` ran out), as :meth:`~formclosure_ros.common.budget.Budget.why` says.
    """

    def __init__(self, message: str, termination) -> None:
        super().__init__(message)
        self.termination = termination
