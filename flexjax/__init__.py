"""flexjax: articulated, flexible spacecraft dynamics in JAX (Tadikonda 1997, Eq. 1-14).

The library never changes global JAX settings: enable float64 at your entry point with
``jax.config.update("jax_enable_x64", True)`` before creating arrays.
"""

from ._eom import Dynamics as Dynamics
from ._eom import StateLayout as StateLayout
from ._eom import StepSchedule as StepSchedule
from ._eom import invariants as invariants
from ._eom import make_schedule as make_schedule
from ._eom import periodic_schedule as periodic_schedule
from ._eom import rest_state as rest_state
from ._esdirk import Kvaerno5Chord as Kvaerno5Chord
from ._extended import compose_small_rotations as compose_small_rotations
from ._extended import extended_response as extended_response
from ._kinematics import rotation_vector as rotation_vector
from ._linear_response import frequency_response as frequency_response
from ._linear_response import linear_steady_response as linear_steady_response
from ._linear_response import state_space as state_space
from ._linearise import FlexibleModel as FlexibleModel
from ._linearise import SystemModes as SystemModes
from ._linearise import flexible_model as flexible_model
from ._linearise import system_modes as system_modes
from ._mass_matrix import kinetic_energy as kinetic_energy
from ._mass_matrix import mass_matrix as mass_matrix
from ._replay import ReplayAdjoint as ReplayAdjoint
from ._schema import SchemaError as SchemaError
from ._schema import is_positive_definite as is_positive_definite
from ._sensitivity import StageSensitivities as StageSensitivities
from ._sensitivity import TangentField as TangentField
from ._simulate import SOLVERS as SOLVERS
from ._simulate import Simulation as Simulation
from ._simulate import SimulationError as SimulationError
from ._simulate import SolverConfig as SolverConfig
from ._simulate import default_adjoint as default_adjoint
from ._simulate import sample_times as sample_times
from ._simulate import simulate as simulate
from ._spacecraft import Appendage as Appendage
from ._spacecraft import Bus as Bus
from ._spacecraft import Motor as Motor
from ._spacecraft import Spacecraft as Spacecraft
from ._spacecraft import axis_rotation as axis_rotation
from ._spacecraft import skew as skew
from ._spacecraft_file import SpacecraftFileError as SpacecraftFileError
from ._spacecraft_file import load_spacecraft as load_spacecraft
from ._spacecraft_file import save_spacecraft as save_spacecraft
from ._spacecraft_file import spacecraft_from_dict as spacecraft_from_dict
from ._spacecraft_file import spacecraft_to_dict as spacecraft_to_dict
from ._steady import periodic_state as periodic_state
from ._steady import step_period as step_period
