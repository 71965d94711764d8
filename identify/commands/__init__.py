"""Sub-commands of the ``identify`` CLI, one module each."""

from . import fem, fit, frequencies, plot, psd, simulate, survey, sweep, synth

ALL: list = [fit, survey, sweep, simulate, synth, frequencies, psd, plot, fem]
