"""flexjax: articulated, flexible spacecraft dynamics in JAX (Tadikonda 1997, Eq. 1-14).

The library never changes global JAX settings: enable float64 at your entry point with
``jax.config.update("jax_enable_x64", True)`` before creating arrays.
"""

from ._eom import (
    Dynamics as Dynamics,
    StateLayout as StateLayout,
    StepSchedule as StepSchedule,
    invariants as invariants,
    make_schedule as make_schedule,
    periodic_schedule as periodic_schedule,
    rest_state as rest_state,
)
from ._kinematics import rotation_vector as rotation_vector
from ._linearise import (
    FlexibleModel as FlexibleModel,
    SystemModes as SystemModes,
    flexible_model as flexible_model,
    system_modes as system_modes,
)
from ._mass_matrix import kinetic_energy as kinetic_energy, mass_matrix as mass_matrix
from ._simulate import (
    SOLVERS as SOLVERS,
    Simulation as Simulation,
    SimulationError as SimulationError,
    SolverConfig as SolverConfig,
    sample_times as sample_times,
    simulate as simulate,
)
from ._spacecraft import (
    Appendage as Appendage,
    Bus as Bus,
    Motor as Motor,
    Spacecraft as Spacecraft,
    axis_rotation as axis_rotation,
    skew as skew,
)
from ._spacecraft_file import (
    SpacecraftFileError as SpacecraftFileError,
    load_spacecraft as load_spacecraft,
    save_spacecraft as save_spacecraft,
    spacecraft_from_dict as spacecraft_from_dict,
    spacecraft_to_dict as spacecraft_to_dict,
)
from ._steady import periodic_state as periodic_state
from ._linear_response import (
    frequency_response as frequency_response,
    linear_steady_response as linear_steady_response,
    state_space as state_space,
)
