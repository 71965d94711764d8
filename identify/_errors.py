"""Errors the CLI reports as a message and a non-zero exit code (no traceback)."""


class UserError(Exception):
    """Bad input from the user: the message names the file, the field and what was expected."""
