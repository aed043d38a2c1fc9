"""Reference physics solver for TFC sliders at a lubricated rough disk."""

from .equilibrium import (
    Equilibrium,
    PressureField,
    PressureResult,
    SolverSettings,
    solve_equilibrium,
    solve_pressure,
)
from .grid import GridSettings, make_grid
from .slider import GF, Conditions, Protrusion, Region, Slider, SliderFormatError, load_slider, recess_from_array
from . import slip

__all__ = [
    "Conditions", "Equilibrium", "GF", "GridSettings", "PressureField", "PressureResult", "Protrusion",
    "Region", "Slider", "SliderFormatError", "SolverSettings", "load_slider", "make_grid",
    "recess_from_array", "slip", "solve_equilibrium", "solve_pressure",
]
