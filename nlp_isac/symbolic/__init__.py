"""Layer 3: the model as CasADi graphs, built once per shape from `nlp_isac.model.secrecy`'s
slot algebra over the CasADi `ops` namespace (`nlp_isac.symbolic.ops`).

One module per concern: `params` (the flat scenario parameter vector), `slot` (the per-slot
graph), `trajectory` (maps over N slots, speed and endpoints), `energy` (the propulsion
energy), `bands` (disk bands), `subspace` and `basis` (designs in a steering basis, M a scalar
input), `samples` (disk samples and their exchange), `packing` (numpy inputs). The public
objects are listed here; docs/design/symbolic.md gives the node and numerics conventions.
"""

from nlp_isac.symbolic.bands import BandFunctions, band_functions, band_pairs, band_sides
from nlp_isac.symbolic.basis import (
    FIXED_BASIS_INPUTS,
    fixed_basis_trajectory_functions,
    tangent_trajectory_functions,
)
from nlp_isac.symbolic.energy import ENERGY_SMOOTHING, EnergyFunctions, energy_functions
from nlp_isac.symbolic.packing import covariance_factor, trajectory_inputs
from nlp_isac.symbolic.params import (
    N_PARAMETERS,
    PARAMETER_NAMES,
    n_parameters,
    parameter_names,
    scenario_parameters,
)
from nlp_isac.symbolic.samples import disk_lower_bounds, exchange_samples, initial_samples
from nlp_isac.symbolic.slot import SENSING_PARAMETRIZATIONS, SLOT_OUTPUTS
from nlp_isac.symbolic.subspace import (
    SUBSPACE_INPUTS,
    hybrid_subspace_trajectory_functions,
    subspace_slot_functions,
    subspace_trajectory_functions,
)
from nlp_isac.symbolic.trajectory import TrajectoryFunctions, trajectory_functions

__all__ = [
    "BandFunctions", "ENERGY_SMOOTHING", "EnergyFunctions",
    "FIXED_BASIS_INPUTS", "N_PARAMETERS", "PARAMETER_NAMES",
    "SENSING_PARAMETRIZATIONS", "SLOT_OUTPUTS", "SUBSPACE_INPUTS", "TrajectoryFunctions",
    "band_functions", "band_pairs", "band_sides", "covariance_factor", "disk_lower_bounds",
    "energy_functions", "exchange_samples", "fixed_basis_trajectory_functions",
    "hybrid_subspace_trajectory_functions", "initial_samples", "n_parameters",
    "parameter_names", "scenario_parameters",
    "subspace_slot_functions", "subspace_trajectory_functions", "tangent_trajectory_functions",
    "trajectory_functions", "trajectory_inputs",
]
