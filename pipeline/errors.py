"""The error type the CLI turns into one clean message and a non-zero exit (no traceback for bad input)."""


class NavpipeError(Exception):
    """Bad input or a broken dataset; the message names the problem and the fix."""
