"""The exceptions of ``identify``: the library raises them, the CLI turns them into a
one-line message and an exit code (:func:`identify.cli.main`).

A message names the settings it concerns in the library's own terms, in backticks: the
attribute of :class:`identify.fit.FitOptions` or :class:`identify.fit.RecordSource`, or
the parameter of the function that refused it (`` `theta_deg` = 45 differs from the
record's header, 0 ``; advice such as "continue with `resume`"). A front end renders
those names its own way (:func:`render_fields`): the command line shows its flags
(:data:`identify.commands._args.FLAGS`)."""

from __future__ import annotations

import re
from collections.abc import Mapping

_FIELD = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)`")


def field_ref(name: str) -> str:
    """How a message names the setting `name`: `` `name` `` (:func:`render_fields`)."""
    return f"`{name}`"


def render_fields(text: str, names: Mapping[str, str]) -> str:
    """`text` with every field reference `` `name` `` of `names` replaced by
    ``names[name]`` (e.g. a command-line flag); other references are kept as they are."""
    return _FIELD.sub(lambda m: names.get(m.group(1), m.group(0)), text)


class UserError(ValueError):
    """Bad input: the message names the file, the field and what was expected.

    **Arguments:**

    - `message`: the whole message, starting with the file or setting it concerns; a
      setting is named in backticks (:func:`field_ref`).
    - `source`: the file the error is about, where there is one.
    - `field`: the field, column or key inside `source`, or the setting (option,
      parameter) the error is about, in the library's terms (``theta_deg``), where there
      is one.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        super().__init__(message)
        self.source = source
        self.field = field

    def render(self, names: Mapping[str, str]) -> str:
        """The message with its field references replaced by `names`
        (:func:`render_fields`)."""
        return render_fields(str(self), names)


class ResourceError(UserError):
    """A run that would not fit the machine (memory), refused before it starts."""


class FitFailed(RuntimeError):
    """A fit that cannot proceed (e.g. the model is invalid at its start point)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds like Ctrl-C (best state kept)."""
