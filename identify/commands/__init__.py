"""Sub-commands of the ``identify`` CLI, one module each."""

from . import fem, frequencies, plot, psd, simulate, synth

ALL: list = [simulate, synth, frequencies, psd, plot, fem]
