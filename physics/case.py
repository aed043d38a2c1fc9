"""One solver setup as one object: a slider, its operating conditions, the grid, the
protrusion profile and the interface, with the discretization and interface tables it
owns.

A :class:`Case` is frozen: a different setup is a different case (:meth:`Case.replace`).
Its model (:class:`physics.reynolds.ReynoldsModel`) is built on first use and kept with
the case; its interface force tables are kept with the model
(:func:`physics.quadrature.interface_forces`), so a case that differs only in its
interface shares the model.  The solvers take a case: :func:`physics.equilibrium.solve_case`
and :func:`~physics.equilibrium.pressure_case`, :func:`physics.continuation.sweep_case`,
:func:`~physics.continuation.trace_case`, :func:`~physics.continuation.locate_case`,
:func:`~physics.continuation.jump_case`, :func:`physics.folds.locate_fold` and
:func:`~physics.folds.locate_end`.  The case's own methods call them (they are imported
when called: those modules come after this one in the data flow), and so do the keyword
forms users call (:func:`physics.solve_equilibrium`, :func:`physics.sweep_protrusion`,
...), through :func:`keyword_case`, which keeps the last few cases so that a loop of keyword
calls on one slider builds its model once.  Design spaces make one case per design
(:func:`physics.dataset.design_case`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

from .grid import GridSettings
from .interface import InterfaceParams
from .quadrature import interface_forces
from .reynolds import ReynoldsModel
from .slider import Conditions, Slider


@dataclass(frozen=True, eq=False)
class Case:
    """A slider with its ``conditions`` (default: the slider's own), ``grid``, protrusion
    ``profile`` (``"B"``, ``"I"``, ``"J"``, a width factor or a unit-peak function) and
    ``interface`` (None: air bearing only)."""

    slider: Slider
    conditions: Conditions | None = None
    grid: GridSettings = field(default_factory=GridSettings)
    profile: object = "B"
    interface: InterfaceParams | None = None

    def __post_init__(self):
        if not isinstance(self.slider, Slider):
            raise TypeError(f"slider must be a physics.Slider, got {type(self.slider).__name__}")
        if self.conditions is None:
            object.__setattr__(self, "conditions", self.slider.conditions)
        if not isinstance(self.conditions, Conditions):
            raise TypeError(f"conditions must be physics.Conditions, got {type(self.conditions).__name__}")
        if not isinstance(self.grid, GridSettings):
            raise TypeError(f"grid must be physics.GridSettings, got {type(self.grid).__name__}")
        if self.interface is not None and not isinstance(self.interface, InterfaceParams):
            raise TypeError(f"interface must be physics.InterfaceParams or None, got {type(self.interface).__name__}")

    def replace(self, **changes) -> Case:
        """The same case with ``changes``: a new case, with a new model unless only the
        interface changes."""
        new = dataclasses.replace(self, **changes)
        if set(changes) <= {"interface"} and "model" in self.__dict__:
            new.__dict__["model"] = self.__dict__["model"]
        return new

    @cached_property
    def model(self) -> ReynoldsModel:
        """The discretization (grid, flux pieces, spacing coefficients) of this case."""
        shape = None
        if self.slider.protrusion is not None or callable(self.profile):
            shape = self.slider.protrusion_map(self.profile)
        return ReynoldsModel(self.slider, self.conditions, self.grid, protrusion=shape)

    @property
    def interface_forces(self):
        """The interface force tables of this case's model (None without an interface)."""
        return interface_forces(self.model, self.interface)

    # -- the solvers on this case (physics.equilibrium, physics.continuation) ----------
    def solve(self, protrusion_nm: float = 0.0, start=None, settings=None):
        """The equilibrium at TP = ``protrusion_nm`` (:func:`physics.solve_equilibrium`)."""
        from .equilibrium import solve_case

        return solve_case(self, protrusion_nm, start, settings)

    def pressure(self, h_te_nm: float, pitch_urad: float, roll_urad: float, protrusion_nm: float = 0.0,
                 settings=None, start=None):
        """The air-bearing pressure at a fixed attitude (:func:`physics.solve_pressure`)."""
        from .equilibrium import pressure_case

        return pressure_case(self, h_te_nm, pitch_urad, roll_urad, protrusion_nm, settings, start)

    def sweep(self, tp_nm=(0.0, 20.0), start=None, settings=None, solver=None, progress=False,
              max_boundaries: int | None = None):
        """One branch through folds (:func:`physics.sweep_protrusion`)."""
        from .continuation import sweep_case

        return sweep_case(self, tp_nm, start, settings, solver, progress, max_boundaries)

    def trace(self, tp_nm=(0.0, 45.0), settings=None, boundaries_only: bool = False):
        """The flying branch through its fold and the contact branch
        (:func:`physics.trace_branches`; ``boundaries_only``: what the onset and end need)."""
        from .continuation import trace_case

        return trace_case(self, tp_nm, settings, boundaries_only)

    def fold(self, start, settings=None):
        """The fold of the branch through ``start``, located directly
        (:func:`physics.folds.locate_fold`)."""
        from .folds import locate_fold

        return locate_fold(self, start, settings)

    def end(self, start, settings=None, approach=None):
        """The end of the contact branch near ``start`` (point C: a symmetric branch point or
        a fold), located directly (:func:`physics.folds.locate_end`; ``approach``: how a
        sharp fold is walked to, there)."""
        from .folds import locate_end

        return locate_end(self, start, settings, approach)

    def locate(self, onset_guess: float, end_guess: float | None = None, tp_nm=(0.0, 45.0), settings=None,
               margin_nm: float = 1.0, chain_step_nm: float = 5.0, method: str = "direct", starts=None):
        """The onset and end near guesses (:func:`physics.locate_boundaries`)."""
        from .continuation import locate_case

        return locate_case(self, onset_guess, end_guess, tp_nm, settings, margin_nm, chain_step_nm, method, starts)


@lru_cache(maxsize=4)  # bounded: holds its sliders (and their models) until pushed out
def _air_case(slider, conditions, grid, profile) -> Case:
    return Case(slider, conditions, grid, profile)


def keyword_case(slider, conditions=None, grid=None, profile="B", interface=None) -> Case:
    """The case of a keyword call (``solve_equilibrium(slider, conditions, grid, ...)``).

    The last four setups (slider object, conditions, grid, profile) are kept, so repeated
    keyword calls on one slider share its model; cases differing only in the interface
    share it too (:meth:`Case.replace`)."""
    if not isinstance(slider, Slider):
        raise TypeError(f"slider must be a physics.Slider, got {type(slider).__name__}")
    conditions = conditions or slider.conditions
    grid = grid or GridSettings()
    try:
        base = _air_case(slider, conditions, grid, profile)
    except TypeError:  # an unhashable profile: a case of its own (it raises if invalid)
        base = Case(slider, conditions, grid, profile)
    return base if interface is None else base.replace(interface=interface)
