"""Reference physics solver for TFC sliders at a lubricated rough disk.

Data flow: slider geometry (``slider``) -> grid (``grid``) -> spacing -> air bearing
(``slip``, ``reynolds``) and interfacial pressures (``interface``, ``quadrature``) -> one
setup as one object, owning its discretization (``case``) -> equilibrium and stiffness
(``equilibrium``) -> sweeps through folds (``continuation``, on the generic engine
``arclength``), boundaries solved for directly (``folds``, on the generic engine
``singular``) -> boundary curves and stability
diagrams (``diagram``) -> the published study (``study``)
and design spaces (``dataset``).
"""

from . import slip
from .case import Case
from .cml import save_cml
from .continuation import (
    Boundary,
    Branch,
    BranchSet,
    ContinuationSettings,
    LocalBoundaries,
    Status,
    locate_boundaries,
    sweep_protrusion,
    trace_branches,
)
from .equilibrium import (
    AttitudeGuess,
    Disturbance,
    Equilibrium,
    PressureField,
    PressureResult,
    SolverSettings,
    SolverState,
    solve_equilibrium,
    solve_pressure,
)
from .grid import GridSettings, make_grid
from .interface import InterfaceParams, interface_pressures, interface_table
from .loading import load_slider
from .slider import (
    GF,
    Conditions,
    Protrusion,
    ProtrusionMap,
    Region,
    Slider,
    SliderFormatError,
    load_protrusion_map,
    recess_from_array,
    save_protrusion_map,
)

__all__ = [
    "AttitudeGuess", "Boundary", "Branch", "BranchSet", "Case", "Conditions", "ContinuationSettings", "Disturbance",
    "Equilibrium", "GF", "GridSettings", "InterfaceParams", "LocalBoundaries", "PressureField", "PressureResult",
    "Protrusion", "ProtrusionMap", "Region", "Slider", "SliderFormatError", "SolverSettings", "SolverState", "Status",
    "interface_pressures", "interface_table", "load_protrusion_map", "load_slider", "locate_boundaries", "make_grid",
    "recess_from_array", "save_cml", "save_protrusion_map", "slip", "solve_equilibrium", "solve_pressure",
    "sweep_protrusion", "trace_branches",
]
