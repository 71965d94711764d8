"""The exceptions of ``identify``: the library raises them, the CLI turns them into a
one-line message and an exit code (:func:`identify.cli.main`)."""

from __future__ import annotations


class UserError(ValueError):
    """Bad input: the message names the file, the field and what was expected.

    **Arguments:**

    - `message`: the whole message, starting with the file or flag it concerns.
    - `source`: the file (or ``--flag``) the error is about, where there is one.
    - `field`: the field, column or key inside `source`, where there is one.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        super().__init__(message)
        self.source = source
        self.field = field


class ResourceError(UserError):
    """A run that would not fit the machine (memory), refused before it starts."""


class FitFailed(RuntimeError):
    """A fit that cannot proceed (e.g. the model is invalid at its start point)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds like Ctrl-C (best state kept)."""
