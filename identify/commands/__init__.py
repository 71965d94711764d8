"""Sub-commands of the ``identify`` CLI, one module each."""

ALL: list = []
