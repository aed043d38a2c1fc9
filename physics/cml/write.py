"""Writing CML files: :func:`write_rail`, :func:`write_run` and :func:`save_cml` (a
project slider as rail.dat + run.dat)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..slider import Region, Slider
from .convert import read_cml
from .format import MAX_POIS, MIN_POIS, SAVE_DISK_RADIUS_M, CMLPolygon, CMLRail, CMLRun


def _num(v) -> str:
    return str(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else repr(float(v))


def _line(*values) -> str:
    return " ".join(_num(v) for v in values)


def _ascii(text: str) -> str:
    return " ".join(text.split()).encode("ascii", "replace").decode("ascii")


def write_rail(rail: CMLRail, path) -> Path:
    """Write ``rail`` as a CML rail.dat (ASCII, one value line per record)."""
    n_poi = len(rail.poi_x_m)
    if len(rail.poi_y_m) != n_poi or not MIN_POIS <= n_poi <= MAX_POIS:
        raise ValueError(f"CML needs {MIN_POIS}..{MAX_POIS} POIs with x and y, got {n_poi} x and "
                         f"{len(rail.poi_y_m)} y")
    out = [_ascii(rail.title) or "CML rail.dat", "xl(m) yl(m) zl(m)",
           _line(rail.length_m, rail.width_m, rail.thickness_m), _line(len(rail.rails), len(rail.walls))]
    for poly in rail.rails:
        out.append(_line(len(poly.vertices_m), int(poly.istep)))
        out += [_line(x, y, int(iw)) for (x, y), iw in zip(poly.vertices_m, poly.wall_indices)]
        out.append(_line(*poly.depths_m))
    if rail.walls:
        out.append(_line(*(len(w.distances_m) for w in rail.walls)))
        for w in rail.walls:
            out += [_line(*w.distances_m), _line(*w.depths_m)]
    out += [_line(rail.taper_length_m, rail.taper_angle_rad, rail.base_recess_m),
            _line(rail.crown_m, rail.camber_m, rail.twist_m), _line(*rail.poi_x_m), _line(*rail.poi_y_m)]
    path = Path(path)
    path.write_text("\n".join(out) + "\n", encoding="ascii", newline="\n")
    return path


def write_run(run: CMLRun, path) -> Path:
    """Write ``run`` as a CML run.dat in the standard Quick4 layout (ASCII).  Sections of
    modified solvers (``extra_sections``) are not written: the standard solver rejects them."""
    r = run
    ialt = len(r.altitudes_m)
    out = [_ascii(r.title) or "CML run.dat", "written by physics.cml", "*****Solution Control*****",
           "istiff isolv ioldgrid iadpt isave", _line(r.istiff, r.isolv, r.ioldgrid, r.iadpt, r.isave),
           "*****Initial Attitude*****", "hm(m) pitch(rad) roll(rad)", _line(r.hm_m, r.pitch_rad, r.roll_rad),
           "*****Runs*****"]
    if r.radii_sort is None:
        out += ["irad irpm ialt", _line(len(r.radii_m), len(r.rpms), ialt)]
    else:
        out += ["irad irpm ialt sort", _line(len(r.radii_m), len(r.rpms), ialt, r.radii_sort)]
    out += ["radii(m)", _line(*r.radii_m), "skews(deg)", _line(*r.skews_deg), "rpm", _line(*r.rpms),
            "altitudes(m)", _line(*r.altitudes_m) if ialt else "0.0",
            "*****Air Parameters*****", "p0(Pa) mfp(m) vis(Pa.s)",
            _line(r.p0_pa, r.mean_free_path_m, r.viscosity_pa_s), "*****Load Parameters*****"]
    susp = (r.suspension_pitch_rad, r.suspension_roll_rad, r.use_stiffness, r.pitch_stiffness_nm_rad,
            r.roll_stiffness_nm_rad)
    if all(s is None for s in susp):
        out += ["f0(kg) xf0(m) yf0(m)", _line(r.load_kg, r.pivot_offset_x_m, r.pivot_offset_y_m),
                "xfs(uNm) yfs(uNm) emax", _line(r.pitch_torque_unm, r.roll_torque_unm, r.emax)]
    else:
        psa, rsa, use, skp, skr = (0 if s is None else s for s in susp)
        out += ["f0(kg) xf0(m) yf0(m) psa(rad) rsa(rad) usestiff",
                _line(r.load_kg, r.pivot_offset_x_m, r.pivot_offset_y_m, float(psa), float(rsa), int(use)),
                "xfs(uNm) yfs(uNm) emax skp skr",
                _line(r.pitch_torque_unm, r.roll_torque_unm, r.emax, float(skp), float(skr))]
    out += ["*****Grid Control*****", "nx ny", _line(r.nx, r.ny), "nsx nsy isymmetry",
            _line(r.nsx, r.nsy, r.isymmetry)]
    for axis, ns, ends, idx, ratios in (("x", r.nsx, r.xnt_m, r.nxt, r.dxr), ("y", r.nsy, r.ynt_m, r.nyt, r.dyr)):
        out += [f"{axis}nt(2..ns{axis})", _line(*ends) if ns > 1 else "",
                f"n{axis}t(2..ns{axis})", _line(*idx) if ns > 1 else "", f"d{axis}r", _line(*ratios)]
    out += ["*****Adaptive Grid*****", "difmax_x decay_x ipmax_x iadaptMode_x",
            _line(r.difmax_x, r.decay_x, r.ipmax_x, r.iadapt_mode_x), "difmax_y decay_y ipmax_y",
            _line(r.difmax_y, r.decay_y, r.ipmax_y)]
    for axis, regions in (("X", r.x_refinement), ("Y", r.y_refinement)):
        a = axis.lower()
        out += [f"*****Mesh Refinement {axis}*****", f"n{a}mr", _line(len(regions)),
                f"{a}ginit {a}gend rlevel{a}"] + [_line(*reg) for reg in regions]
    out.append("*****Reynolds Equation*****")
    rey = [r.idisc, r.iqpo, r.akmax, r.slip_beta, r.slip_gamma, r.accom]
    names = "idisc iqpo akmax slip_beta slip_gamma accom"
    if r.max_mg_nest is not None:
        rey.append(r.max_mg_nest)
        names += " max_mg_nest"
    out += [names, _line(*rey), "*****Partial Contact*****"]
    if r.ahc_j is None and r.bhc_jm6 is None:
        out += ["icmod rsik cta", _line(r.icmod, r.rsik_m, r.cta_m2)]
    else:
        out += ["icmod rsik cta ahc bhc",
                _line(r.icmod, r.rsik_m, r.cta_m2, r.ahc_j or 0.0, r.bhc_jm6 or 0.0)]
    out += ["rasp eyoung ydst elecpot", _line(r.rasp_m, r.eyoung_pa, r.ydst_pa, r.elecpot_v),
            "frcoe pratio", _line(r.frcoe, r.pratio), "*****Sensitivities*****", "crninc cbrinc twstinc",
            _line(r.crown_inc_m, r.camber_inc_m, r.twist_inc_m), "tlnginc tanginc sldinc",
            _line(r.taper_length_inc_m, r.taper_angle_inc_rad, r.load_inc_kg), "ptqinc(uNm) rtqinc(uNm) rcsinc",
            _line(r.pitch_torque_inc_unm, r.roll_torque_inc_unm, r.recess_inc_m), "iwscale", _line(r.iwscale),
            "*****Additional Parameters*****", "output_shear use_imf do_humidity humidity temperature standard_air",
            _line(r.output_shear, r.use_imf, int(r.do_humidity), r.humidity_pct, r.temperature_c,
                  int(r.standard_air)),
            "*****End of Input Data*****"]
    path = Path(path)
    path.write_text("\n".join(out) + "\n", encoding="ascii", newline="\n")
    return path


def _save_pois(slider: Slider) -> list[tuple[float, float]]:
    """The four POIs :func:`save_cml` writes: the transducer, then the trailing edge of the
    pad it sits on (the last region containing it) at the transducer's y and at the pad's
    two trailing corners, nudged 1e-8 L inside (CML's POI heights include the local depth:
    points at x = L would read the recess behind the pad).  A transducer on no region:
    the trailing-edge centre and the slider's two trailing corners."""
    L, W = slider.length_m, slider.width_m
    tx, ty = slider.transducer_m
    eps = 1e-8 * L
    pads = [r for r in slider.regions if bool(r.contains(np.array(tx), np.array(ty)))]
    if pads:
        poly = np.asarray(pads[-1].polygon, float)
        x_te, y_lo, y_hi = poly[:, 0].max() - eps, poly[:, 1].min() + eps, poly[:, 1].max() - eps
        pts = [(x_te, ty), (x_te, y_lo), (x_te, y_hi)]
        depth = float(slider.recess(np.array(tx), np.array(ty)))
        xs, ys = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        if np.allclose(slider.recess(xs, ys), depth, rtol=0, atol=1e-12):
            return [(tx, ty), *pts]
    return [(tx, ty), (L, W / 2), (L, 0.0), (L, W)]


def save_cml(slider: Slider, directory) -> Path:
    """Write ``slider`` (a region slider) as ``rail.dat`` and ``run.dat`` in ``directory``.

    Regions become flat rails (istep 1, no walls) in painting order, with the base recess,
    no taper, crown, camber or twist.  POIs: the transducer, then three points on the
    trailing edge of its pad (:func:`_save_pois`; CML reads at least 4).  The disk: the conditions'
    ``disk_radius_m``, or for a uniform-speed slider ``SAVE_DISK_RADIUS_M`` (10 m), with
    the rpm that gives the slider's speed there (at 10 m the velocity varies by ~1e-5
    across the slider) and CML skew = -skew_deg (see
    :meth:`CMLRun.conditions`); the file's own air (``standard_air 0``), load in kg-force
    (gf / 1000), pivot offsets from the centre, static torques in µN m.  Returns the folder.
    """
    if slider.recess_fn is not None:
        raise ValueError(f"slider {slider.name!r} is defined by recess_fn; only region sliders can be "
                         "written as CML rails (write its CMLRail with write_rail instead)")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    L, W = slider.length_m, slider.width_m
    c = slider.conditions
    # a rotating-disk slider keeps its radius; a uniform-speed one goes far out on the disk
    radius = c.disk_radius_m if c.disk_radius_m is not None else SAVE_DISK_RADIUS_M
    pois = _save_pois(slider)
    rail = CMLRail(
        length_m=L, width_m=W, thickness_m=slider.thickness_m, base_recess_m=slider.base_recess_m,
        rails=tuple(CMLPolygon(tuple(map(tuple, reg.polygon)), (0,) * len(reg.polygon), 1, (reg.recess_m,))
                    for reg in slider.regions),
        poi_x_m=tuple(p[0] for p in pois), poi_y_m=tuple(p[1] for p in pois),
        title=f"CML Version 4.032 rail.dat ({slider.name}, written by physics.cml)")
    slip = {"fk": 3, "first_order": 1, "continuum": 0}[c.slip]
    run = CMLRun(
        title=f"CML Version 4.032 run.dat ({slider.name}, written by physics.cml)",
        radii_m=(radius,), skews_deg=(-c.skew_deg if c.skew_deg else 0.0,),
        rpms=(c.speed_m_s * 60 / (2 * math.pi * radius),),
        p0_pa=c.ambient_pressure_pa, mean_free_path_m=c.mean_free_path_m, viscosity_pa_s=c.viscosity_pa_s,
        load_kg=c.load_gf / 1e3, pivot_offset_x_m=slider.pivot_m[0] - L / 2,
        pivot_offset_y_m=slider.pivot_m[1] - W / 2, pitch_torque_unm=c.pitch_static_torque_n_m * 1e6,
        roll_torque_unm=c.roll_static_torque_n_m * 1e6, iqpo=slip, standard_air=False,
        use_imf=int(bool(c.imf_a_j or c.imf_b_jm6)), ahc_j=c.imf_a_j, bhc_jm6=c.imf_b_jm6)
    write_rail(rail, directory / "rail.dat")
    write_run(run, directory / "run.dat")
    return directory


def regions_slider_from_cml(rail_path, run_path=None) -> Slider:
    """The CML slider as a *region* slider (the JSON form), for ``python -m physics convert``.

    Only flat rails over a base recess translate into regions exactly; ramp rails, wall
    profiles, taper, crown, camber, twist and user geometry do not, and raise
    ``ValueError`` naming them (use :func:`slider_from_cml`, which honours them all)."""
    slider, rail, _ = read_cml(rail_path, run_path)
    bad = []
    if any(r.is_ramp for r in rail.rails):
        bad.append("ramp rails")
    if rail.walls and any(i and i <= len(rail.walls) for r in rail.rails for i in r.wall_indices):
        bad.append("wall profiles")
    for name, v in (("taper", rail.taper_depth_m), ("crown", rail.crown_m), ("camber", rail.camber_m),
                    ("twist", rail.twist_m)):
        if v:
            bad.append(name)
    if rail.user_geometry_files:
        bad.append("user geometry files")
    if bad:
        raise ValueError(f"{rail.path or 'rail.dat'}: cannot be written as JSON regions: it has {', '.join(bad)}")
    regions = tuple(Region(name=f"rail {k + 1}", recess_m=r.depth_m, polygon=tuple(r.vertices_m))
                    for k, r in enumerate(rail.rails))
    return Slider(name=slider.name, length_m=slider.length_m, width_m=slider.width_m,
                  thickness_m=slider.thickness_m, base_recess_m=rail.base_recess_m, regions=regions,
                  transducer_m=slider.transducer_m, pivot_m=slider.pivot_m, conditions=slider.conditions,
                  description=f"converted from {rail.path or 'rail.dat'}")
