"""Loading a slider from any of its forms: a built-in name, a JSON file
(:mod:`physics.slider`) or CML Air's rail.dat/run.dat (:mod:`physics.cml`)."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

from .cml import slider_from_cml
from .slider import Slider, load_protrusion_map, slider_from_json_text


def builtin_sliders() -> list[str]:
    """Names of the sliders shipped with the package."""
    folder = resources.files("physics") / "sliders"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_slider(name_or_path: str | Path = "femto-public", run: str | Path | None = None,
                protrusion: str | Path | None = None) -> Slider:
    """Load a slider by built-in name (``"femto-public"``), from a JSON file, or from a CML
    Air ``rail.dat`` (with its ``run.dat`` as ``run`` for the operating conditions; without
    it the slider gets default conditions).  ``protrusion``: a protrusion map file
    (:func:`physics.slider.load_protrusion_map`: CSV or NPZ) that replaces the slider's
    protrusion (CML files carry none)."""
    slider = _load(name_or_path, run)
    if protrusion is None:
        return slider
    return dataclasses.replace(slider, protrusion=load_protrusion_map(protrusion))


def _load(name_or_path, run) -> Slider:
    path = Path(name_or_path)
    if path.suffix.lower() == ".dat" or (path.is_dir() and (path / "rail.dat").exists()):
        if not path.exists():
            raise FileNotFoundError(f"CML rail file {str(path)!r} does not exist")
        return slider_from_cml(path, run)
    if run is not None:
        raise ValueError("run= is for CML rail.dat sliders; a JSON slider carries its own operating block")
    if path.suffix.lower() == ".json" or path.exists():
        if not path.exists():
            raise FileNotFoundError(f"slider file {str(path)!r} does not exist")
        text, source = path.read_text(encoding="utf-8"), str(path)
    else:
        res = resources.files("physics") / "sliders" / f"{name_or_path}.json"
        if not res.is_file():
            raise ValueError(
                f"unknown slider {str(name_or_path)!r}: not a file, and not one of the built-in "
                f"sliders {builtin_sliders()}"
            )
        text, source = res.read_text(encoding="utf-8"), f"{name_or_path} (built-in)"
    return slider_from_json_text(text, source)
