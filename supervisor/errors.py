"""Errors that the CLI reports to the user as one line and exit code 2.

Anything raised as :class:`UserError` (or a ``ValueError`` from argument
validation in the lower layers) is bad input, never a bug: the CLI prints
its message without a traceback. :func:`leaves` looks through trio's exception groups
at what was raised.
"""


class UserError(Exception):
    """Bad input from the user: a scenario, an argument, a path."""


def leaves(exc: BaseException) -> list[BaseException]:
    """The exceptions inside ``exc``'s (nested) exception groups, or ``[exc]``."""
    if isinstance(exc, BaseExceptionGroup):
        return [leaf for e in exc.exceptions for leaf in leaves(e)]
    return [exc]
