"""Errors that the CLI reports to the user as one line and exit code 2.

Anything raised as :class:`UserError` (or a ``ValueError`` from argument
validation in the lower layers) is bad input, never a bug: the CLI prints
its message without a traceback.
"""


class UserError(Exception):
    """Bad input from the user: a scenario, an argument, a path."""
