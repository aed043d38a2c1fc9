"""CML Air slider files (``rail.dat``, ``run.dat``): read them into a :class:`Slider`, write them back.

The layout and semantics follow the CML Air static solver ("Quick4", version 4.032), as
described in the project's ``cml-format.md``:

* Both files are read *by position*, record by record, the way the Fortran code reads
  them.  Label lines are skipped whatever they say, except the few header lines whose
  **number of words** (split on spaces only) selects how many values the next line holds,
  and the ``Additional Parameters`` block, which is matched by keyword.
* Value lines are read list-directed: tokens separated by blanks, tabs or commas; only the
  first N are used; a short line continues onto the next one(s); ``d``/``D`` exponents and
  ``r*value`` repeats are accepted; a zero-item read consumes one line.
* Files are decoded as Latin-1 (CML writes a ``µ`` byte, 0xB5, in run.dat labels);
  LF and CRLF line ends are accepted.
* A malformed file raises :class:`physics.slider.SliderFormatError` naming the file, the
  line and the field; so does a value outside the physical ranges of
  :data:`physics.slider.PHYSICAL_RANGES` (checked in the file's units: m, kg-force, µN m,
  rpm; the message suggests the unit that was probably meant), a rail that lies entirely
  outside the slider outline [0, xl] x [0, yl] or has a vertex more than 10 slider sizes
  away, and a geometry :func:`cml_recess` cannot build.  A rail that reaches past the
  outline by more than 1 % of the slider's length (in x) or width (in y) gives a
  :class:`physics.slider.SliderGeometryWarning` (CML rails often overshoot an edge a
  little; the overhang is clipped, as CML evaluates the depth on the slider only).
  Features the project does not support raise ``NotImplementedError`` (see :func:`read_cml`).

Units are SI throughout (m, rad, N; CML's own units -- kg-force loads, µN m torques,
degrees of skew -- appear only in the ``CMLRun`` fields named for them).

Public API: :func:`read_rail`, :func:`read_run` (dataclasses :class:`CMLRail`,
:class:`CMLRun`), :func:`cml_recess` (the depth map), :func:`slider_from_cml` /
:func:`read_cml` (a :class:`Slider`), :func:`save_cml`, :func:`write_rail`,
:func:`write_run`.  One module per step: ``format`` (the files' contents as data, CML's
standard air and tolerances) -> ``read`` (the two readers) -> ``geometry`` (the depth map)
-> ``convert`` (a Slider) -> ``write`` (files from a Slider or the data).
"""

from .convert import poi_heights_nm, read_cml, slider_from_cml
from .format import MAX_POIS, MIN_POIS, SAVE_DISK_RADIUS_M, CMLPolygon, CMLRail, CMLRun, CMLWall, CMLWarning
from .geometry import cml_recess
from .read import read_rail, read_run
from .write import regions_slider_from_cml, save_cml, write_rail, write_run

__all__ = [
    "MAX_POIS", "MIN_POIS", "SAVE_DISK_RADIUS_M", "CMLPolygon", "CMLRail", "CMLRun", "CMLWall", "CMLWarning",
    "cml_recess", "poi_heights_nm", "read_cml", "read_rail", "read_run", "regions_slider_from_cml", "save_cml",
    "slider_from_cml", "write_rail", "write_run",
]
