"""One solver setup as one object: a slider, its operating conditions, the grid, the
protrusion profile and the interface, with the discretization and interface tables it
owns, and the solves, sweeps and boundary searches on it.

A :class:`Case` is frozen: a different setup is a different case
(:meth:`Case.replace`).  Its model (:class:`physics.reynolds.ReynoldsModel`) and interface
force tables are built on first use and kept with the case.  Its solves still go through
the keyword functions (:func:`physics.solve_equilibrium`, :func:`physics.sweep_protrusion`,
...), which find the same model in :func:`physics.equilibrium.get_model`'s small cache (a
model that has left that cache is rebuilt, with the same result); moving the drivers onto
the case is the next step.  Design spaces make one case per design
(:func:`physics.dataset.design_case`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

from .continuation import (
    Branch,
    BranchSet,
    ContinuationSettings,
    LocalBoundaries,
    locate_boundaries,
    sweep_protrusion,
    trace_branches,
)
from .equilibrium import (
    Equilibrium,
    SolverSettings,
    SolverState,
    get_interface,
    get_model,
    solve_equilibrium,
    solve_pressure,
)
from .grid import GridSettings
from .interface import InterfaceParams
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
        """The same case with ``changes`` (a new case: new model when the geometry changes)."""
        return dataclasses.replace(self, **changes)

    @property
    def _kw(self) -> dict:
        return dict(conditions=self.conditions, grid=self.grid, profile=self.profile)

    @cached_property
    def model(self) -> ReynoldsModel:
        """The discretization (grid, flux pieces, spacing coefficients) of this case."""
        return get_model(self.slider, self.conditions, self.grid, self.profile)

    @property
    def interface_forces(self):
        """The interface force tables of this case's model (None without an interface)."""
        return get_interface(self.model, self.interface)

    def solve(self, protrusion_nm: float = 0.0, start: Equilibrium | SolverState | None = None,
              settings: SolverSettings | None = None) -> Equilibrium:
        """The equilibrium at TP = ``protrusion_nm`` (:func:`physics.solve_equilibrium`)."""
        return solve_equilibrium(self.slider, protrusion_nm=protrusion_nm, interface=self.interface, start=start,
                                 settings=settings, **self._kw)

    def pressure(self, h_te_nm: float, pitch_urad: float, roll_urad: float, protrusion_nm: float = 0.0,
                 settings: SolverSettings | None = None):
        """The air-bearing pressure at a fixed attitude (:func:`physics.solve_pressure`)."""
        return solve_pressure(self.slider, h_te_nm, pitch_urad, roll_urad, protrusion_nm=protrusion_nm,
                              settings=settings, **self._kw)

    def sweep(self, tp_nm=(0.0, 20.0), start: Equilibrium | None = None,
              settings: ContinuationSettings | None = None, solver: SolverSettings | None = None,
              progress=False, max_boundaries: int | None = None) -> Branch:
        """One branch through folds (:func:`physics.sweep_protrusion`)."""
        return sweep_protrusion(self.slider, tp_nm, interface=self.interface, start=start, settings=settings,
                                solver=solver, progress=progress, max_boundaries=max_boundaries, **self._kw)

    def trace(self, tp_nm=(0.0, 45.0), settings: ContinuationSettings | None = None) -> BranchSet:
        """The flying branch through its fold and the contact branch
        (:func:`physics.trace_branches`)."""
        return trace_branches(self.slider, tp_nm, interface=self.interface, settings=settings, **self._kw)

    def locate(self, onset_guess: float, end_guess: float | None = None, tp_nm=(0.0, 45.0),
               settings: ContinuationSettings | None = None, margin_nm: float = 1.0,
               chain_step_nm: float = 5.0) -> LocalBoundaries:
        """The onset and end near guesses (:func:`physics.locate_boundaries`)."""
        return locate_boundaries(self.slider, onset_guess, end_guess, tp_nm, interface=self.interface,
                                 settings=settings, margin_nm=margin_nm, chain_step_nm=chain_step_nm, **self._kw)
