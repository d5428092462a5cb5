"""Domain exceptions of formclosure_ros.

Every bad input to the library (a file that is not a mesh, a face index out of
range, a friction coefficient that is not positive, ...) raises
:class:`InvalidInputError` with a one-line message that says what was wrong.
"""


class FormClosureError(Exception):
    """Base class of every exception raised by formclosure_ros."""


class InvalidInputError(FormClosureError, ValueError):
    """An input (mesh, faces, parameters, initial points) is unusable.

    The message is one line, suitable for a CLI's stderr or a service
    response's ``message`` field.
    """
