"""Sub-commands of the ``identify`` CLI, one module each."""

from . import fem, fit, frequencies, plot, psd, simulate, synth

ALL: list = [fit, simulate, synth, frequencies, psd, plot, fem]
