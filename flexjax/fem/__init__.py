"""Finite-element component modes after Nguyen & Hughes (UTIAS Report 205, 1976).

Elements (beam, tensioned plate, rigid bodies), assembly, constraints, the
differentiable generalised eigenproblem, fixed-free component modes with their
momentum coefficients alpha, h (the GOES-8 schema), the CTS-like array, and the
system-level analysis of Section 2 (unconstrained modes, inertance, modal gains,
stored angular momentum), and the finite-element input of a CTS-like spacecraft
(``flexjax.fem.cts/1``: `load_cts_input`, `analyse_cts`). Nothing here changes global JAX
settings; the only file read is the one handed to `load_cts_input`.
"""

from ._assembly import Structure as Structure
from ._assembly import assemble as assemble
from ._assembly import rotation_rows as rotation_rows
from ._assembly import slope_rows as slope_rows
from ._assembly import translation_rows as translation_rows
from ._beam import cantilever_beam as cantilever_beam
from ._constraints import constraint_matrix as constraint_matrix
from ._cts import CTSArray as CTSArray
from ._cts import CTSMesh as CTSMesh
from ._cts import cts_constraint as cts_constraint
from ._cts import cts_mesh as cts_mesh
from ._cts import cts_rigid_properties as cts_rigid_properties
from ._cts import cts_structure as cts_structure
from ._eigen import frequencies_hz as frequencies_hz
from ._eigen import generalized_eigh as generalized_eigh
from ._elements import beam_elastic_stiffness as beam_elastic_stiffness
from ._elements import beam_initial_stress_stiffness as beam_initial_stress_stiffness
from ._elements import beam_mass as beam_mass
from ._elements import line_mass_eq102 as line_mass_eq102
from ._elements import plate_initial_stress_stiffness as plate_initial_stress_stiffness
from ._elements import plate_mass as plate_mass
from ._elements import rigid_body_mass as rigid_body_mass
from ._elements import skew as skew
from ._export import appendage_from_record as appendage_from_record
from ._export import appendage_record as appendage_record
from ._export import mode_names as mode_names
from ._input import CTS_SCHEMA as CTS_SCHEMA
from ._input import CTSAnalysis as CTSAnalysis
from ._input import CTSInput as CTSInput
from ._input import analyse_cts as analyse_cts
from ._input import cts_input_from_dict as cts_input_from_dict
from ._input import load_cts_input as load_cts_input
from ._modes import ComponentModes as ComponentModes
from ._modes import component_modes as component_modes
from ._modes import modal_sums as modal_sums
from ._modes import rigid_mass_matrix as rigid_mass_matrix
from ._system import ComponentAppendage as ComponentAppendage
from ._system import HybridSystem as HybridSystem
from ._system import gyroscopic_frequencies as gyroscopic_frequencies
from ._system import hybrid_system as hybrid_system
from ._system import inertance as inertance
from ._system import modal_gains as modal_gains
from ._system import unconstrained_modes as unconstrained_modes
