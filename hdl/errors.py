"""The project's user-error type: :class:`RobocordicError`.

Validation code in every layer raises it for input a user gave (an option value, a file, a robot
field); the ``robocordic`` command prints its message as one ``robocordic: error:`` line and exits
with status 2.  Any other exception, including a plain ``ValueError``, is a bug and keeps its
traceback.
"""

__all__ = ["RobocordicError"]


class RobocordicError(ValueError):
    """Bad input from the user: the message names the parameter (option, file, row, field) and what
    is allowed.  A ``ValueError`` subclass, so library callers catching ``ValueError`` still do."""
