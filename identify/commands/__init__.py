"""Sub-commands of the ``identify`` CLI, one module each."""

from . import fem, fit, frequencies, plot, psd, simulate, sweep, synth

ALL: list = [fit, sweep, simulate, synth, frequencies, psd, plot, fem]
