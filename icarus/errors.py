"""Errors that mean "the user asked for something wrong".

The CLI turns an ``IcarusUserError`` into one line on stderr and exit status 2,
never a traceback. Everything else is a bug and keeps its traceback.
"""


class IcarusUserError(ValueError):
    """Bad input: the message names the value, the cause and the fix."""
