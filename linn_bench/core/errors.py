"""Errors that the command line reports as one line, without a traceback."""


class UsageError(ValueError):
    """Bad input from the user: an unknown name, a malformed option, a missing file.

    The message names what was wrong and what is allowed. The CLI prints it and exits with code 2.
    """
