"""CML files to a :class:`physics.Slider` (:func:`read_cml`, :func:`slider_from_cml`)
and CML's points-of-interest heights."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..slider import Conditions, Slider, SliderFormatError
from .format import CMLRail, CMLRun, CMLWarning
from .geometry import cml_recess
from .read import read_rail, read_run


def _resolve(rail_path, run_path):
    rail_path = Path(rail_path)
    if rail_path.is_dir():
        folder = rail_path
        found = {p.name.lower(): p for p in folder.iterdir()}
        if "rail.dat" not in found:
            raise FileNotFoundError(f"no rail.dat in {str(folder)!r}")
        rail_path = found["rail.dat"]
        if run_path is None and "run.dat" in found:
            run_path = found["run.dat"]
    return rail_path, (Path(run_path) if run_path is not None else None)


def read_cml(rail_path, run_path=None) -> tuple[Slider, CMLRail, CMLRun | None]:
    """Read CML Air files into a :class:`Slider`, and return the parsed files too.

    ``rail_path`` may be a folder: then its ``rail.dat`` and, if ``run_path`` is not given,
    its ``run.dat`` (when present) are read.  Without run.dat the conditions are
    ``Conditions()``.  The slider is named after the folder (for a file called rail.dat)
    or the file.  Its ``transducer_m`` is the first POI (CML's "H(1)") when it lies on the
    slider, else the trailing-edge centre; ``pivot_m`` is the geometric centre plus the
    pivot offsets.  POIs and the disk's radius/rpm/skew stay on the returned
    :class:`CMLRail` / :class:`CMLRun`.  Features Conditions does not carry (contact,
    extra cases, ...) are listed in a :class:`CMLWarning`; ones that would change what it
    does carry (unsupported slip model, suspension stiffness, humidity) raise
    NotImplementedError.
    """
    rail_path, run_path = _resolve(rail_path, run_path)
    rail = read_rail(rail_path)
    run = read_run(run_path) if run_path is not None else None
    surface = cml_recess(rail)
    L, W = rail.length_m, rail.width_m
    conditions = Conditions()
    pivot = (L / 2, W / 2)
    notes = []
    if run is not None:
        conditions = run.conditions()
        pivot = (L / 2 + run.pivot_offset_x_m, W / 2 + run.pivot_offset_y_m)
        if not (0 <= pivot[0] <= L and 0 <= pivot[1] <= W):
            raise SliderFormatError(f"{run.path}: the pivot {pivot} m (centre + offsets) lies outside the "
                                    "slider; physics.Slider cannot represent it")
        dropped = run.dropped_features()
        if dropped:
            warnings.warn(f"{run.path}: not carried by physics.Conditions: {'; '.join(dropped)}",
                          CMLWarning, stacklevel=2)
        radius, skew, rpm, _ = run.first_case()
        notes.append(f"disk R = {radius * 1e3:g} mm, skew {skew:g} deg, {rpm:g} rpm")
    for source, messages in ((rail.path, rail.messages), (run and run.path, run.messages if run else ())):
        for msg in messages:
            warnings.warn(f"{source}: CML: {msg}", CMLWarning, stacklevel=2)
    pois = rail.pois_m
    transducer = pois[0] if pois and 0 <= pois[0][0] <= L and 0 <= pois[0][1] <= W else (L, W / 2)
    notes.append("POIs (mm): " + ", ".join(f"({x * 1e3:g}, {y * 1e3:g})" for x, y in pois))
    name = rail_path.parent.resolve().name if rail_path.name.lower() == "rail.dat" else rail_path.stem
    sources = str(rail_path) + (f" + {run_path}" if run_path is not None else "")
    try:
        slider = Slider(
            name=name, length_m=L, width_m=W, thickness_m=rail.thickness_m, base_recess_m=rail.base_recess_m,
            transducer_m=transducer, pivot_m=pivot, conditions=conditions, recess_fn=surface,
            step_edges_m=tuple(map(tuple, surface.step_edges().tolist())),
            description=f"CML Air {sources}: {rail.title}; " + "; ".join(notes))
    except ValueError as exc:
        raise SliderFormatError(f"{sources}: physics.Slider cannot represent this slider: {exc}") from None
    return slider, rail, run


def poi_heights_nm(slider: Slider, h_te_nm: float, pitch_urad: float, roll_urad: float, pois_m) -> list[float]:
    """Spacing (nm) at points of interest (x, y) in m, by CML's POI arithmetic: the ABS
    reference plane at the attitude (h at the trailing-edge centre, pitch, roll) plus the
    local depth of ``slider`` (no thermal protrusion)."""
    L, W = slider.length_m, slider.width_m
    x = np.array([p[0] for p in pois_m], float)
    y = np.array([p[1] for p in pois_m], float)
    h = h_te_nm * 1e-9 + pitch_urad * 1e-6 * (L - x) - roll_urad * 1e-6 * (y - W / 2) + slider.recess(x, y)
    return [float(v) for v in h * 1e9]


def slider_from_cml(rail_path, run_path=None) -> Slider:
    """A :class:`Slider` from CML Air files (see :func:`read_cml`)."""
    return read_cml(rail_path, run_path)[0]
