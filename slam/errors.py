"""The one exception type for bad user input."""


class InputError(Exception):
    """Bad input from the user: the message names the file (and line) and what was expected.

    The command line prints it as one line and exits with code 2.
    """
