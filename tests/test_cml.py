"""CML Air rail.dat / run.dat import and export (physics.cml).

References: "doc" is the project's CML format description (cml-format.md, section given
per test); "Quick4" is the CML Air solver source it describes.  Every test writes its own
small files; the one test that reads the real example folders runs only with
HDI_CML_EXAMPLES=/path/to/cml-examples.
"""

import dataclasses
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from physics import GF, Conditions, SliderFormatError, load_slider
from physics.cml import (
    SAVE_DISK_RADIUS_M,
    CMLWarning,
    cml_recess,
    read_cml,
    read_rail,
    read_run,
    save_cml,
    slider_from_cml,
    write_rail,
    write_run,
)

MM, UM, NM = 1e-3, 1e-6, 1e-9
POIS = ((0.9, 0.25), (0.8, 0.25), (0.7, 0.25), (0.6, 0.25))


def rail_dat(path, rails, walls=(), *, size=(1.0, 0.5, 0.2), taper=(0.0, 0.0), base_nm=1000.0,
             ccc_nm=(0.0, 0.0, 0.0), pois=POIS, eol="\n"):
    """Write a rail.dat: ``rails`` = [(istep, [(x_mm, y_mm, iw), ...], [depth_nm, ...])],
    ``walls`` = [([s_um, ...], [r_nm, ...])].  Returns the path."""
    lines = ["test rail.dat", "xl(m) yl(m) zl(m)", " ".join(f"{v * MM!r}" for v in size),
             f"{len(rails)} {len(walls)}"]
    for istep, verts, depths in rails:
        lines.append(f"{len(verts)} {istep}")
        lines += [f"{x * MM!r} {y * MM!r} {iw}" for x, y, iw in verts]
        lines.append(" ".join(f"{d * NM!r}" for d in depths))
    if walls:
        lines.append(" ".join(str(len(s)) for s, _ in walls))
        for s, r in walls:
            lines += [" ".join(f"{v * UM!r}" for v in s), " ".join(f"{v * NM!r}" for v in r)]
    lines += [f"{taper[0] * MM!r} {taper[1]!r} {base_nm * NM!r}", " ".join(f"{v * NM!r}" for v in ccc_nm),
              " ".join(f"{x * MM!r}" for x, _ in pois), " ".join(f"{y * MM!r}" for _, y in pois)]
    path = Path(path)
    path.write_bytes((eol.join(lines) + eol).encode("latin-1"))
    return path


def rect(x0, y0, x1, y1, iw=0):
    return [(x0, y0, iw), (x1, y0, iw), (x1, y1, iw), (x0, y1, iw)]


RUN = """CML run.dat written by a test
REPORT BUGS
***************Solution Control***************
istiff isolv   ioldg   iadpt   isave
 0      {isolv}       0       1       1
***************Intial Attitude***************
hm(m)          pitch(rad)     roll(rad)
{attitude}
***************Runs***************
{runs_header}
{runs}
radii(m)
{radii}
skews(deg)
{skews}
RPMs
{rpms}
altitudes(m)
{alts}
***************Air Parameters***************
p0(pa)         al(m)          vis(nsm^-2)
{air}
***************Load Parameters***************
{load_header}
{load}
xfs(uNm)       yfs(uNm)       emax           skp            skr
{torques}
***************Grid Control***************
nx      ny
 201     201
nsx      nsy     isymm
 1       1       0
xnt(i), i = 2, nsx

nxt(i), i = 2, nsx

dxr(i), i = 1, nsx
 1
ynt(i), i = 2, nsy

nyt(i), i = 2, nsy

dyr(i), i = 1, nsy
 1
**************Adaptive Grid****************
difmax_x        decay_x        ipmax_x      iadaptmode_x
 100            50             0            1
difmax_y        decay_y        ipmax_y
 40             50             0
********Mesh Refinement in X Direction*******
numXRegions
{nxmr}
Lower         Upper          Amount
{xregions}*******Mesh Refinement in Y Direction********
numYRegions
0
Lower         Upper          Amount
***************Reynolds Equation***************
ischeme imodel akmax beta gamma accommodation mgnest
 2 {iqpo} 1.0E-7 {slip} 1.0 4
***************Partial Contact***************
{contact_header}
{contact}
rdsasp(m)      eyoung(pa)     yldstr(pa)     elecpot(v)
1.0E-8 1.0E+10 1.0E+12 0.0
frcoe          pratio
 0.3            0.3
{extra}***************Sensitivities***************
crowninc(m)    camberinc(m)   twistinc(m)
0 0 0
tlnginc(m)     tanginc(rad)   loadinc(kg)
0 0 0
ptrqinc        rtrquinc       recessinc(m)
0 0 0
iwscale
 1
{additional}"""

RUN_DEFAULTS = dict(
    isolv=1, attitude="5.0E-009 1.0E-004 0.0E+000", runs_header="irad irpm ialt sort", runs="1 1 1 0",
    radii="2.7E-002", skews="5.5", rpms="1.0E+004", alts="0.0", air="1.0135E+005 5.5300E-008 1.8060E-005",
    load_header="f0(kg) xf0(m) yf0(m) psa rsa usestiff", load="8.0E-004 6.3E-005 0 0 0 0",
    torques="0.32 0 1e-4 1.745e-5 1.745e-5", nxmr="0", xregions="", iqpo=3, slip="6.0 6.0",
    contact_header="icmodel stdasp(m) dnsasp(m^-2) ConstantA ConstantB", contact="0 3.0E-10 1.0E+12 1.0E-19 1.0E-76",
    extra="",
    additional="*****Additional Parameters*****\n  output_shear use_imf use_standard_air\n  0 0 1\n"
               "*****Comments*****\nanything\n")


def run_dat(path, eol="\n", **fields):
    text = RUN.format(**{**RUN_DEFAULTS, **fields})
    path = Path(path)
    path.write_bytes(text.replace("\n", eol).encode("latin-1"))
    return path


def off_edge_grid(L, W, n=41):
    """Sample points that avoid polygon edges (which may fall either way in a region slider)."""
    return np.meshgrid(np.linspace(0, L, n) + 1.37e-7, np.linspace(0, W, n - 7) + 0.91e-7)


# ---------------------------------------------------------------------------------------
# rail.dat geometry


def test_flat_rails_are_painted_last_listed_wins_with_boundary_inside(tmp_path):
    """doc §2.2: base recess, then the last listed rail containing the point; boundary inside."""
    rails = [(1, rect(0.1, 0.1, 0.6, 0.4), [200.0]), (1, rect(0.4, 0.2, 0.9, 0.3), [0.0]),
             (1, [(0.05, 0.45, 0), (0.25, 0.45, 0), (0.05, 0.49, 0)], [-5.0])]  # a triangle
    rail = read_rail(rail_dat(tmp_path / "rail.dat", rails))
    assert len(rail.rails) == 3 and rail.rails[2].vertices_m[1] == pytest.approx((0.25 * MM, 0.45 * MM))
    d = cml_recess(rail)
    pts = {(0.2, 0.2): 200, (0.5, 0.25): 0, (0.8, 0.25): 0, (0.95, 0.25): 1000, (0.2, 0.05): 1000,
           (0.1, 0.25): 200, (0.1, 0.1): 200, (0.6, 0.35): 200, (0.0999, 0.25): 1000,  # edges, vertex
           (0.1, 0.46): -5, (0.2, 0.465): 1000, (0.2, 0.455): -5, (0.15, 0.475): 1000}  # slanted edge
    x = np.array([p[0] for p in pts]) * MM
    y = np.array([p[1] for p in pts]) * MM
    np.testing.assert_allclose(d(x, y) / NM, list(pts.values()), atol=1e-9)
    # listed the other way round, the 200 nm rail wins the overlap
    rev = read_rail(rail_dat(tmp_path / "rev.dat", rails[1::-1]))
    assert cml_recess(rev)(np.array(0.5 * MM), np.array(0.25 * MM)) == pytest.approx(200 * NM)
    # the Slider: recess_fn; every rail edge is a step edge (the flux segments are cut
    # there) and the axis-parallel ones get grid lines
    s = slider_from_cml(tmp_path / "rail.dat")
    assert s.recess_fn is not None and s.name == tmp_path.name and s.conditions == Conditions()
    edges = {tuple(np.round(e / MM, 9)) for e in s.step_edges()}
    for r in rail.rails:
        v = [tuple(np.round(np.array(p) / MM, 9)) for p in r.vertices_m]
        assert {(*v[k - 1], *v[k]) for k in range(len(v))} <= edges
    fx, fy = s.feature_lines()
    vertical = {e[0] for e in edges if e[0] == e[2]}
    horizontal = {e[1] for e in edges if e[1] == e[3]}
    assert {round(v / MM, 9) for v in fx} == {v for v in vertical if 0 < v < s.length_m / MM}
    assert {round(v / MM, 9) for v in fy} == {v for v in horizontal if 0 < v < s.width_m / MM}
    assert {0.1, 0.4, 0.6, 0.9} <= {round(v / MM, 9) for v in fx}
    assert s.recess(x, y) == pytest.approx(d(x, y))


def test_ramp_rail_is_the_plane_through_vertices_1_to_3_and_gets_no_walls(tmp_path):
    """doc §2.1c: istep 0 gives d = a x + b y + c through the depths at vertices 1-3; §2.3:
    ramps never get walls."""
    verts = [(0.2, 0.1, 1), (0.8, 0.1, 1), (0.8, 0.4, 1), (0.2, 0.4, 1)]
    rail = read_rail(rail_dat(tmp_path / "rail.dat", [(0, verts, [100.0, 400.0, 700.0])],
                              walls=[([0.0, 10.0], [0.0, 500.0])]))
    assert rail.rails[0].is_ramp and rail.rails[0].depths_m == pytest.approx((100 * NM, 400 * NM, 700 * NM))
    # vertex 1 -> 2 adds 300 nm over 0.6 mm in x, vertex 2 -> 3 adds 300 nm over 0.3 mm in y
    x = np.array([0.2, 0.8, 0.8, 0.2, 0.5, 0.35, 0.19, 0.5]) * MM
    y = np.array([0.1, 0.1, 0.4, 0.4, 0.25, 0.3, 0.25, 0.405]) * MM
    want = 100 + (x / MM - 0.2) / 0.6 * 300 + (y / MM - 0.1) / 0.3 * 300
    want[6:] = 1000  # outside the ramp: base recess, no wall band
    np.testing.assert_allclose(cml_recess(rail)(x, y) / NM, want, rtol=1e-12)


WALL = ([-2.0, 8.0], [0.0, 100.0])  # r(s) = 10 nm per µm of (s + 2 µm), from 2 µm inside to 8 µm outside


def wall_slider(tmp_path, **kw):
    """A 0 nm pad [0.4, 0.6] x [0.15, 0.35] mm with WALL on every edge, over a 30 nm step
    [0.6, 0.7] x [0.1, 0.4] listed first, on a 1000 nm base."""
    rails = [(1, rect(0.6, 0.1, 0.7, 0.4), [30.0]), (1, rect(0.4, 0.15, 0.6, 0.35, iw=1), [0.0])]
    return read_rail(rail_dat(tmp_path / "rail.dat", rails, walls=[WALL], **kw))


def test_wall_band_min_rule_replacement_inside_and_convex_corner(tmp_path):
    """doc §2.3 (Quick4 pointrecess/wallprofile): depth r(s) across the band; outside the
    polygon min(r, painted); inside it replaces the painted depth; beyond the flush band of a
    convex corner the distance is to the edge's end vertex (table shifted so s_1 -> 0), and
    past the rounding the painted depth stays."""
    d = cml_recess(wall_slider(tmp_path))
    c = math.cos(math.radians(235)), math.sin(math.radians(235))
    inner = (0.402, 0.152)  # the pad's corner moved 2 µm inward (s_1 = -2 µm): where rounding is centred
    cases = [
        ((0.4 - 0.003, 0.25), 50.0),  # left edge, s = 3 µm over the 1000 nm base: r(3) = 50
        ((0.4 - 0.009, 0.25), 1000.0),  # past s_n = 8 µm: the painted base
        ((0.4 + 0.001, 0.25), 10.0),  # inside, s = -1 µm: r = 10 replaces the pad's 0
        ((0.4 + 0.003, 0.25), 0.0),  # inside, beyond s_1: the pad
        ((0.6 + 0.0005, 0.25), 25.0),  # right edge over the 30 nm step, s = 0.5 µm: r = 25 < 30
        ((0.6 + 0.003, 0.25), 30.0),  # s = 3 µm: r = 50 > 30, the wall cannot deepen the step
        ((0.5, 0.35 + 0.004), 60.0),  # top edge, s = 4 µm
        ((inner[0] + 0.006 * c[0], inner[1] + 0.006 * c[1]), 60.0),  # corner, 6 µm from the inner corner
        ((inner[0] + 0.011 * c[0], inner[1] + 0.011 * c[1]), 1000.0),  # corner, past the 10 µm rounding
    ]
    x = np.array([p[0] for p, _ in cases]) * MM
    y = np.array([p[1] for p, _ in cases]) * MM
    np.testing.assert_allclose(d(x, y) / NM, [v for _, v in cases], atol=1e-6)
    # without the rounding the corner points would get the band value r(s) at their distance
    # from the bottom edge: 4.9 µm -> 69 nm, 9 µm -> past the band
    assert 0.15 - y[7] / MM == pytest.approx(0.00291, abs=1e-5)
    # the grid gets lines on the axis-aligned band edges
    s = slider_from_cml(tmp_path / "rail.dat")
    fx, fy = s.feature_lines()
    assert np.isclose(fx, 0.392 * MM).any() and np.isclose(fx, 0.608 * MM).any()
    assert np.isclose(fy, 0.142 * MM).any() and np.isclose(fy, 0.358 * MM).any()


def test_walls_only_on_flat_rails_shallower_than_the_base(tmp_path):
    """doc §2.3: walls apply to rails with istep != 0 and depth < base recess; an index above
    the number of walls means none (Quick4 checkRail)."""
    rails = [(1, rect(0.2, 0.1, 0.4, 0.4, iw=1), [1000.0]),  # at the base: no walls
             (1, rect(0.6, 0.1, 0.8, 0.4, iw=2), [0.0])]  # wall 2 does not exist
    d = cml_recess(read_rail(rail_dat(tmp_path / "rail.dat", rails, walls=[WALL])))
    x = np.array([0.2 - 0.003, 0.2 + 0.001, 0.6 - 0.003, 0.6 + 0.001]) * MM
    np.testing.assert_allclose(d(x, np.full(4, 0.25 * MM)) / NM, [1000, 1000, 1000, 0], atol=1e-9)


def test_taper_only_deepens(tmp_path):
    """doc §2.4.1: d = max(d, xt ht (1 - x/xt)) for x < xt; taper depth xt*ht at the LE."""
    rails = [(1, rect(0.0, 0.0, 0.3, 0.5), [0.0]), (1, rect(0.0, 0.3, 0.3, 0.5), [200.0])]
    rail = read_rail(rail_dat(tmp_path / "rail.dat", rails, taper=(0.05, 2e-3)))  # 50 µm, 2 mrad: 100 nm
    assert rail.taper_depth_m == pytest.approx(100 * NM)
    x = np.array([0.0, 0.025, 0.049, 0.06, 0.0, 0.01]) * MM
    y = np.array([0.1, 0.1, 0.1, 0.1, 0.4, 0.4]) * MM
    np.testing.assert_allclose(cml_recess(rail)(x, y) / NM, [100, 50, 2, 0, 200, 200], atol=1e-6)


def test_crown_camber_twist_signs(tmp_path):
    """doc §2.4.2: d -= 4 crown xi(1-xi) + 4 camber eta(l-eta)/l^2 + 4 twist (x-L/2)(y-W/2)/(L W);
    positive crown/camber bring the middle closer to the disk; twist is +twist at (L, W)."""
    rail = read_rail(rail_dat(tmp_path / "rail.dat", [], base_nm=0.0, ccc_nm=(10.0, 4.0, 3.0)))
    L, W = 1.0, 0.5
    x = np.array([L / 2, L, 0, L, 0, L / 4, L / 2]) * MM
    y = np.array([W / 2, W, 0, 0, W, W / 2, 0]) * MM
    want = [-14, -3, -3, 3, 3, -7.5 - 4, -10]
    np.testing.assert_allclose(cml_recess(rail)(x, y) / NM, want, atol=1e-9)
    # the doc's worked tfc3 point (§6.1): crown 15 nm, camber 5 nm, at (0.80, 0.35) mm on 0.85 x 0.70
    tfc = read_rail(rail_dat(tmp_path / "tfc.dat", [(1, rect(0, 0, 0.85, 0.7), [0.0])], size=(0.85, 0.7, 0.23),
                             ccc_nm=(15.0, 5.0, 0.0), pois=((0.83, 0.35),) * 4))
    assert cml_recess(tfc)(np.array(0.80 * MM), np.array(0.35 * MM)) / NM == pytest.approx(-8.32, abs=0.01)


def test_colinear_vertex_is_removed_like_cml(tmp_path):
    """Quick4 colinear: a vertex on a straight edge is dropped (harmless without walls); with
    walls CML keeps the wall indices by position, which a warning reports."""
    verts = [(0.2, 0.1, 0), (0.5, 0.1, 0), (0.8, 0.1, 0), (0.8, 0.4, 0), (0.2, 0.4, 0)]
    plain = read_rail(rail_dat(tmp_path / "a.dat", [(1, verts, [0.0])]))
    box = read_rail(rail_dat(tmp_path / "b.dat", [(1, rect(0.2, 0.1, 0.8, 0.4), [0.0])]))
    X, Y = off_edge_grid(1 * MM, 0.5 * MM)
    np.testing.assert_array_equal(cml_recess(plain)(X, Y), cml_recess(box)(X, Y))
    walled = [(x, y, 1) for x, y, _ in verts[:4]] + [(0.2, 0.4, 0)]
    rail = read_rail(rail_dat(tmp_path / "c.dat", [(1, walled[2:] + walled[:2], [0.0])], walls=[WALL]))
    with pytest.warns(CMLWarning, match="removes colinear vertices"):
        cml_recess(rail)


# ---------------------------------------------------------------------------------------
# parsing


def test_list_directed_wrapping_d_exponents_repeats_and_commas(tmp_path):
    """doc §0: list-directed reads continue onto following lines and ignore extra tokens;
    d/D exponents, commas, tabs and r*value repeats; a zero-item read consumes one line."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])])
    lines = rail.read_text().splitlines()
    lines[2] = "1.0D-3, 0.5d-3\t2.0d-4  extra tokens ignored"
    lines[-1] = "2*2.5d-4"  # the POI y list, wrapped onto a second line
    lines.append("0.25e-3,\t0.25E-3")
    rail.write_text("\n".join(lines) + "\n")
    r = read_rail(rail)
    assert (r.length_m, r.width_m, r.thickness_m) == (1e-3, 0.5e-3, 2e-4)
    assert r.poi_y_m == (2.5e-4,) * 4 and len(r.poi_x_m) == 4
    run = read_run(run_dat(tmp_path / "run.dat", attitude="5.0d-9\n  1.0D-4, 0.0", runs="1 1\n 1 0",
                           nxmr="1", xregions="7.85D-4 8.435d-4\n 6\n"))
    assert (run.hm_m, run.pitch_rad, run.roll_rad) == (5e-9, 1e-4, 0.0)
    assert run.altitudes_m == (0.0,) and run.rpms == (1e4,)  # everything after the wraps is in place
    assert run.x_refinement == ((7.85e-4, 8.435e-4, 6.0),) and run.iwscale == 1 and run.accom == 1.0


def test_values_wrapped_before_the_pois_shift_cmls_poi_count(tmp_path):
    """Quick4 GetMaxRailPts counts the POIs in a first pass that reads one line per vertex
    and per depth line; a wrapped vertex line makes it count the words of another line (here
    the crown line: 3 words, so CML reads its minimum of 4 POIs of the 5 given)."""
    pois = POIS + ((0.5, 0.25),)
    path = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])], pois=pois)
    lines = path.read_text().splitlines()
    x, y, iw = lines[5].split()
    lines[5:6] = [f"{x} {y}", iw]  # the second vertex's wall index on its own line
    path.write_text("\n".join(lines) + "\n")
    rail = read_rail(path)
    assert len(rail.poi_x_m) == 4 and rail.poi_x_m == tuple(p[0] * MM for p in pois[:4])
    assert "CML counts the POIs on line 13 (3 words), not on the POI x line 14" in rail.messages[0]
    with pytest.warns(CMLWarning, match="counts the POIs"):
        slider_from_cml(path)


def test_crlf_and_latin1_micro_sign(tmp_path):
    """doc §0: CML's run.dat has a Latin-1 µ (0xB5) in the torque labels; CRLF line ends."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])], eol="\r\n")
    run = run_dat(tmp_path / "run.dat", eol="\r\n")
    data = run.read_bytes().replace(b"xfs(uNm)", b"xfs(\xb5NM)")
    assert b"\xb5" in data and b"\r\n" in data
    run.write_bytes(data)
    s, r, u = read_cml(rail, run)
    assert r.length_m == 1e-3 and r.poi_y_m == (0.25 * MM,) * 4
    assert u.pitch_torque_unm == 0.32 and s.conditions.pitch_static_torque_n_m == pytest.approx(0.32e-6)
    assert u.standard_air is True and u.additional == (("output_shear", 0.0), ("use_imf", 0.0),
                                                       ("use_standard_air", 1.0))


@pytest.mark.parametrize("edit, where, what", [
    (lambda ls: ls.__setitem__(3, "two 0"), "line 4", "'numRails' expected an integer, got 'two'"),
    (lambda ls: ls.__setitem__(5, "1.0e-4 1.0e-4 1.0"), "line 6", "'iw' expected an integer, got '1.0'"),
    (lambda ls: ls.__setitem__(4, "2 1"), "line 5", "rail 1: expected npoints >= 3, got 2"),
    (lambda ls: ls.__setitem__(2, "1e-3 0.5e-3 0.2e-3µm"), "line 3", "'zl' expected a finite number"),
    (lambda ls: ls.__delitem__(-1), "line 14", "end of file, expected POI y list"),
    (lambda ls: ls.__setitem__(9, "0.0,,0.1"), "line 10", "null values"),
])
def test_malformed_rail_dat_names_line_and_field(tmp_path, edit, where, what):
    path = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])])
    lines = path.read_text(encoding="latin-1").splitlines()
    edit(lines)
    path.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    with pytest.raises(SliderFormatError) as exc:
        read_rail(path)
    msg = str(exc.value)
    assert isinstance(exc.value, ValueError) and str(path) in msg and f"{where}:" in msg and what in msg, msg


@pytest.mark.parametrize("fields, where, what", [
    (dict(load="0.8 gf 6.3e-5 0 0 0 0"), "line 25", "'xf0' expected a finite number, got 'gf'"),
    (dict(runs="0 1 1 0"), "line 11", "irad must be within 1..100"),
    (dict(additional="*****Additional Parameters*****\nuse_imf\n"), "line 79", "end of file, expected the "
                                                                               "parameter values line"),
])
def test_malformed_run_dat_names_line_and_field(tmp_path, fields, where, what):
    path = run_dat(tmp_path / "run.dat", **fields)
    with pytest.raises(SliderFormatError) as exc:
        read_run(path)
    msg = str(exc.value)
    assert str(path) in msg and f"{where}:" in msg and what in msg, msg
    lines = run_dat(tmp_path / "ok.dat").read_text().splitlines()
    n = lines.index("ischeme imodel akmax beta gamma accommodation mgnest")  # cut before this header
    truncated = tmp_path / "short.dat"
    truncated.write_text("\n".join(lines[:n]) + "\n")
    with pytest.raises(SliderFormatError, match=f"line {n + 1}: end of file, expected the Reynolds header line"):
        read_run(truncated)


# ---------------------------------------------------------------------------------------
# geometry against the outline, physical ranges, corrupt counts (the holes)


def test_rail_entirely_outside_the_slider_is_an_error_naming_rail_and_line(tmp_path):
    rails = [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0]), (1, rect(1.1, 0.1, 1.3, 0.4), [100.0])]  # slider 1 x 0.5 mm
    path = rail_dat(tmp_path / "rail.dat", rails)
    with pytest.raises(SliderFormatError, match=r"rail\.dat: line 11: rail 2: lies entirely outside the slider "
                                                r"outline \[0, 1\] x \[0, 0.5\] mm"):
        read_rail(path)
    # the same through the Slider loaders
    with pytest.raises(SliderFormatError, match="rail 2: lies entirely outside"):
        load_slider(path)
    # a rail in um where mm were meant lies far away
    path = rail_dat(tmp_path / "far.dat", [(1, rect(100, 100, 900, 400), [0.0])])
    with pytest.raises(SliderFormatError, match=r"line 5: rail 1: has a vertex at \(100, 100\) mm, more than 10"):
        read_rail(path)


def test_rail_partly_outside_warns_small_overshoot_does_not(tmp_path):
    from physics.slider import SliderGeometryWarning

    path = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0]),
                                            (1, rect(0.8, 0.3, 1.2, 0.45), [50.0])])
    with pytest.warns(SliderGeometryWarning, match=r"rail\.dat: line 11: rail 2 reaches 0\.2 mm past the trailing "
                                                   r"edge x = 1 mm: 50\s*% of its area lies outside"):
        s = slider_from_cml(path)
    assert s.recess(np.array(0.95 * MM), np.array(0.35 * MM)) == pytest.approx(50 * NM)
    # rails drawn a micrometre past the edges (as CML files do, e.g. flying-td's rail 1) load silently
    path = rail_dat(tmp_path / "edge.dat", [(1, [(-0.001, -0.001, 0), (1.001, -0.001, 0), (1.001, 0.501, 0),
                                                 (-0.001, 0.501, 0)], [0.0])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        slider_from_cml(path)


@pytest.mark.parametrize("edit, where, what", [
    (lambda ls: ls.__setitem__(9, "1.5"), "line 10", "rail 1 depth (m) = 1.5 is outside the physical range "
                                                     "[-0.001, 0.001] m (recess depth or height); did you pass "
                                                     "micrometres (µm)? use 1.5e-06"),
    (lambda ls: ls.__setitem__(2, "1.0 0.5 0.2"), "line 3", "slider size: xl (m) = 1 is outside the physical range "
                                                            "[1e-05, 0.1] m (slider length/width); did you pass "
                                                            "millimetres (mm)? use 0.001"),
    (lambda ls: ls.__setitem__(11, "0 0 10"), "line 12", "twist (m) = 10 is outside"),
    (lambda ls: ls.__setitem__(10, "0.05 0.5 0"), "line 11", "taper depth xt * ht (m) = 0.025 is outside"),
    (lambda ls: ls.__setitem__(3, "1 100000000000"), "line 11", "wall point counts: expected 100000000000 values"),
    (lambda ls: ls.__setitem__(9, "9" * 400), "line 10", "'depth' expected a finite number, got '999"),
])
def test_rail_dat_ranges_and_corrupt_counts(tmp_path, edit, where, what):
    path = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])])
    lines = path.read_text(encoding="latin-1").splitlines()
    edit(lines)
    path.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    with pytest.raises(SliderFormatError) as exc:
        read_rail(path)
    msg = str(exc.value)
    assert str(path) in msg and f"{where}:" in msg and what in msg, msg


def test_huge_repeat_counts_and_integers_are_read_without_expanding(tmp_path):
    path = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.9, 0.4), [0.0])])
    lines = path.read_text(encoding="latin-1").splitlines()
    lines[11] = "999999999999*0.0"  # crown camber twist: a repeat far longer than the record
    path.write_text("\n".join(lines) + "\n", encoding="latin-1")
    rail = read_rail(path)
    assert (rail.crown_m, rail.camber_m, rail.twist_m) == (0.0, 0.0, 0.0)
    lines[3] = "1" + "0" * 30 + " 0"  # numRails: an integer no Fortran reads
    path.write_text("\n".join(lines) + "\n", encoding="latin-1")
    with pytest.raises(SliderFormatError, match="line 4: .*'numRails' expected an integer of at most 18 digits"):
        read_rail(path)


def _run_line(path, text):
    return path.read_text(encoding="latin-1").splitlines().index(text) + 1


@pytest.mark.parametrize("fields, value_line, what", [
    (dict(load="2.0 6.3E-005 0 0 0 0"), "2.0 6.3E-005 0 0 0 0",
     "load f0 (kg-force) = 2 is outside the physical range [1e-05, 0.1] kgf (suspension load); did you pass "
     "gram-force (gf)? use 0.002"),
    (dict(rpms="-7200"), "-7200", "rpm[1] must be a finite number > 0, got -7200"),
    (dict(radii="27"), "27", None),  # 27 m is far out but not unphysical for the range check
    (dict(radii="2.7E-006"), "2.7E-006", "radius[1] (m) = 2.7e-06 is outside the physical range [0.0001, 10000] m"),
    (dict(skews="95"), "95", "skew[1] must be within (-90, 90) degrees, got 95"),
    (dict(alts="1e6"), "1e6", "altitude[1] = 1e+06 m is outside the range [-10000, 40000] m"),
    (dict(torques="3.2e5 0 1e-4 1.745e-5 1.745e-5"), "3.2e5 0 1e-4 1.745e-5 1.745e-5",
     "pitch static torque xfs (µN m) = 320000 is outside the physical range [-1000, 1000] µN m"),
    (dict(additional="*****Additional Parameters*****\n  temperature\n  1e300\n"), "  1e300",
     "additional parameter 'temperature' = 1e+300: the temperature must be within (-273.15, 1000] degrees C"),
    (dict(air="1.0135E+002 5.5300E-008 1.8060E-005",
          additional="*****Additional Parameters*****\n  use_standard_air\n  0\n"),
     "1.0135E+002 5.5300E-008 1.8060E-005", "air parameters: p0 (Pa) = 101.35 is outside the physical range "
                                            "[1000, 1e+07] Pa (ambient pressure); did you pass kilopascals (kPa)?"),
])
def test_run_dat_ranges_name_line_and_field(tmp_path, fields, value_line, what):
    path = run_dat(tmp_path / "run.dat", **fields)
    if what is None:
        read_run(path)
        return
    with pytest.raises(SliderFormatError) as exc:
        read_run(path)
    msg = str(exc.value)
    assert str(path) in msg and f"line {_run_line(path, value_line)}:" in msg and what in msg, msg


def test_conditions_cml_cannot_represent_are_format_errors(tmp_path):
    """A speed outside the physical range (radius x rpm) and a pivot off the slider are
    SliderFormatError (a ValueError) naming the file."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.8, 0.4), [0.0])], size=(0.85, 0.7, 0.23))
    with pytest.raises(SliderFormatError, match=r"run\.dat: radius 100\.0 m, rpm 10000\.0: speed_m_s = 104720 is "
                                                r"outside"):
        read_cml(rail, run_dat(tmp_path / "run.dat", radii="100"))
    with pytest.raises(SliderFormatError, match=r"run\.dat: the pivot .* lies outside the slider"):
        read_cml(rail, run_dat(tmp_path / "run.dat", load="8.0E-004 6.3E-003 0 0 0 0"))


# ---------------------------------------------------------------------------------------
# run.dat -> Conditions


def test_run_dat_to_conditions(tmp_path):
    """doc §3, §4, §6.2 (the tfc3 values): standard air replaces the file's air; speed
    2 pi R rpm / 60; pivot at the centre plus the offsets; kg-force load; µN m torques."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.8, 0.4), [0.0])], size=(0.85, 0.7, 0.23))
    s, _, run = read_cml(rail, run_dat(tmp_path / "run.dat"))
    c = s.conditions
    assert c.ambient_pressure_pa == pytest.approx(101325) and c.mean_free_path_m == pytest.approx(68.6e-9, abs=0.05e-9)
    assert c.viscosity_pa_s == pytest.approx(1.837e-5, abs=5e-9)
    assert (run.p0_pa, run.mean_free_path_m) == (1.0135e5, 5.53e-8)  # the file's own values are kept
    assert c.speed_m_s == pytest.approx(28.274, abs=1e-3) and c.slip == "fk"
    # CML: U = u cos s, V = -u sin s at the centre; Conditions' velocity must be the same vector
    u, v = run.disk_velocity_m_s(0.85e-3 / 2, 0.35e-3, 0.85e-3, 0.7e-3)
    assert c.velocity_m_s == pytest.approx((float(u), float(v)), rel=1e-12) and v < 0
    u_te, v_te = run.disk_velocity_m_s(0.85e-3, 0.35e-3, 0.85e-3, 0.7e-3)
    assert (u_te, v_te) == pytest.approx((28.144, -3.155), abs=1e-3)  # doc §6.2
    assert c.load_gf == pytest.approx(0.8) and c.load_n == pytest.approx(0.8 * GF)
    assert s.pivot_m == pytest.approx((0.425e-3 + 63e-6, 0.35e-3))
    assert c.pitch_static_torque_n_m == pytest.approx(0.32e-6) and c.roll_static_torque_n_m == 0
    assert s.transducer_m == (0.85e-3, 0.35e-3)  # POI 1 (0.9, 0.25) mm is off this slider: the TE centre
    assert run.first_case() == (0.027, 5.5, 1e4, 0.0) and run.solver_grid == (209, 209)
    assert (run.suspension_pitch_rad, run.use_stiffness, run.pitch_stiffness_nm_rad) == (0.0, 0, 1.745e-5)
    # standard_air 0: the file's air; short headers: 3 values
    own = read_run(run_dat(tmp_path / "own.dat", runs_header="irad irpm ialt", runs="1 1 0", alts="ignored",
                           load_header="f0 xf0 yf0", load="2e-3 -1e-5 2e-5",
                           additional="***Additional Parameters***\nstandard_air\n0\n"))
    assert own.conditions().ambient_pressure_pa == 1.0135e5 and own.conditions().mean_free_path_m == 5.53e-8
    assert (own.altitudes_m, own.radii_sort, own.suspension_pitch_rad) == ((), None, None)
    assert (own.pivot_offset_x_m, own.pivot_offset_y_m, own.load_kg) == (-1e-5, 2e-5, 2e-3)
    # a tab does not separate words of a [word count] header: "f0\txf0\typf0\tpsa" is one word
    tabbed = read_run(run_dat(tmp_path / "tab.dat", load_header="f0\txf0\tyf0\tpsa\trsa\tusestiff",
                              load="8e-4 0 0", torques="0.1 0.2 1e-4"))
    assert tabbed.suspension_pitch_rad is None and tabbed.roll_torque_unm == 0.2


@pytest.mark.parametrize("iqpo, slip, model", [(0, "6 6", "continuum"), (1, "6 6", "first_order"),
                                               (5, "6 6", "fk"), (8, "6 0", "first_order"), (2, "6 6", None),
                                               (8, "6 6", None)])
def test_slip_models(tmp_path, iqpo, slip, model):
    """doc §3.3: iqpo 0 continuum, 1 first order, 3/4/5 FK; others have no equivalent here."""
    run = read_run(run_dat(tmp_path / "run.dat", iqpo=iqpo, slip=slip))
    if model is None:
        with pytest.raises(NotImplementedError, match=f"iqpo={iqpo}"):
            run.conditions()
    else:
        assert run.conditions().slip == model


def test_features_conditions_cannot_carry(tmp_path):
    """doc §3.4-3.7: suspension stiffness raises; IMF (icmod 3 legacy switch or use_imf) is
    carried into Conditions (A, B); the SBL_params section of a modified solver is kept in
    CMLRun and reported."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.8, 0.4), [0.0])])
    stiff = run_dat(tmp_path / "stiff.dat", load="8e-4 0 0 1e-3 0 1")
    with pytest.raises(NotImplementedError, match="usestiff 1"):
        slider_from_cml(rail, stiff)
    sbl = ("********SBL_params********\n  g_lube_thick(m)  g_air_diam(m)  if_mod_fh\n"
           "  1.0E-009  0.3E-009  1\n")
    imf = run_dat(tmp_path / "imf.dat", contact="3 5e-10 5e15 1e-19 1e-76", extra=sbl,
                  additional="*****Additional Parameters*****\nuse_standard_air\n1\n")
    with pytest.warns(CMLWarning, match="SBL_params"):
        s, _, run = read_cml(rail, imf)
    assert (run.use_imf, run.icmod, run.ahc_j, run.bhc_jm6) == (1, 0, 1e-19, 1e-76)
    assert (s.conditions.imf_a_j, s.conditions.imf_b_jm6) == (1e-19, 1e-76)
    assert run.extra_sections[0][1] == (("g_lube_thick(m)", 1e-9), ("g_air_diam(m)", 3e-10), ("if_mod_fh", 1.0))
    assert run.iwscale == 1 and s.conditions.load_gf == pytest.approx(0.8)
    contact = read_run(run_dat(tmp_path / "c.dat", contact="1 5e-10 5e15 1e-19 1e-76",
                               additional="***Additional Parameters***\nuse_imf\n1\n"))
    assert contact.bhc_jm6 == 0 and contact.contact_on  # doc §3.4: B = 0 with IMF and contact


def test_user_geometry_is_refused(tmp_path):
    """doc §2.4.3: Usergeom01.dat next to the files would change the depth; not supported."""
    rail = rail_dat(tmp_path / "rail.dat", [(1, rect(0.1, 0.1, 0.8, 0.4), [0.0])])
    (tmp_path / "Usergeom01.dat").write_text("0 1 0 0.5\n2 2\n1 1\n1 1\n")
    with pytest.raises(NotImplementedError, match="Usergeom01.dat"):
        slider_from_cml(rail)


# ---------------------------------------------------------------------------------------
# writing


def test_json_to_cml_to_json_round_trip(tmp_path):
    """Task: slider_from_cml(save_cml(femto)) equals physics.load_slider('femto-public') in
    recess (off the polygon edges), pivot, transducer and conditions."""
    a = load_slider("femto-public")
    folder = save_cml(a, tmp_path / "femto")
    for name in ("rail.dat", "run.dat"):
        (folder / name).read_bytes().decode("ascii")
    b = slider_from_cml(folder)
    X, Y = off_edge_grid(a.length_m, a.width_m, 57)
    np.testing.assert_allclose(b.recess(X, Y), a.recess(X, Y), rtol=1e-12, atol=0)
    assert b.pivot_m == pytest.approx(a.pivot_m, rel=1e-12) and b.transducer_m == pytest.approx(a.transducer_m)
    assert (b.length_m, b.width_m, b.thickness_m) == (a.length_m, a.width_m, a.thickness_m)
    for f in dataclasses.fields(Conditions):
        if f.name == "disk_radius_m":  # CML always has a disk: save_cml puts the slider at 10 m
            assert b.conditions.disk_radius_m == SAVE_DISK_RADIUS_M
            continue
        va, vb = getattr(a.conditions, f.name), getattr(b.conditions, f.name)
        assert vb == (va if isinstance(va, str) else pytest.approx(va, rel=1e-12, abs=1e-300)), f.name
    # a skewed, torqued, first-order variant keeps its conditions too (skew sign included)
    c = Conditions(speed_m_s=9.0, skew_deg=-12.0, load_n=3 * GF, pitch_static_torque_n_m=0.3e-6,
                   roll_static_torque_n_m=-0.1e-6, slip="first_order", mean_free_path_m=60e-9, imf_a_j=1e-19,
                   imf_b_jm6=1e-76)
    v = slider_from_cml(save_cml(a.replace(conditions=c, pivot_m=(0.4e-3, 0.36e-3)), tmp_path / "v"))
    for f in dataclasses.fields(Conditions):
        if f.name == "disk_radius_m":
            assert v.conditions.disk_radius_m == SAVE_DISK_RADIUS_M
            continue
        want = getattr(c, f.name)
        assert getattr(v.conditions, f.name) == (want if isinstance(want, str) else pytest.approx(want, rel=1e-12)), \
            f.name
    # a rotating-disk slider keeps its radius
    r = slider_from_cml(save_cml(a.replace(conditions=dataclasses.replace(c, disk_radius_m=0.03)), tmp_path / "r"))
    assert r.conditions.disk_radius_m == pytest.approx(0.03, rel=1e-12)
    assert r.conditions.speed_m_s == pytest.approx(9.0, rel=1e-12)
    assert v.pivot_m == pytest.approx((0.4e-3, 0.36e-3), rel=1e-12)
    rail, run = read_rail(folder / "rail.dat"), read_run(folder / "run.dat")
    assert run.radii_m == (10.0,) and run.disk_speed_m_s == pytest.approx(15.0, rel=1e-14)
    assert len(rail.pois_m) == 4 and rail.pois_m[0] == pytest.approx(a.transducer_m)
    with pytest.raises(ValueError, match="recess_fn"):
        save_cml(b, tmp_path / "again")


def test_written_files_read_back_identically(tmp_path):
    """write_rail/write_run produce the standard layout: reading them back gives the same
    data (ramps, walls, taper, crown, refinement regions, optional forms)."""
    rail = wall_slider(tmp_path, taper=(0.05, 1e-3), ccc_nm=(5.0, 2.0, -1.0))
    rail = dataclasses.replace(rail, rails=rail.rails + read_rail(rail_dat(
        tmp_path / "ramp.dat", [(0, rect(0.05, 0.05, 0.3, 0.2), [10.0, 20.0, 40.0])])).rails)
    (tmp_path / "out").mkdir()
    again = read_rail(write_rail(rail, tmp_path / "out" / "rail.dat"))
    assert dataclasses.replace(again, path=rail.path, title=rail.title) == rail
    X, Y = np.meshgrid(np.linspace(0, 1e-3, 37), np.linspace(0, 0.5e-3, 23))
    np.testing.assert_array_equal(cml_recess(again)(X, Y), cml_recess(rail)(X, Y))
    run = read_run(run_dat(tmp_path / "run.dat", nxmr="1", xregions="7.85e-4 8.4e-4 6\n", runs_header="a b c",
                           runs="2 1 0", radii="0.02 0.03", skews="-3 1", alts="", contact_header="icmod rsik cta",
                           contact="0 3e-10 1e12"))
    back = read_run(write_run(run, tmp_path / "out" / "run.dat"))
    diff = [f.name for f in dataclasses.fields(run) if getattr(run, f.name) != getattr(back, f.name)]
    assert diff == ["path", "additional"], diff
    assert run.first_case()[:2] == (0.03, 1.0)  # radii solved in order of |skew|
    with pytest.raises(ValueError, match="4..250 POIs"):
        write_rail(dataclasses.replace(rail, poi_x_m=rail.poi_x_m[:3], poi_y_m=rail.poi_y_m[:3]), tmp_path / "x")


# ---------------------------------------------------------------------------------------
# the real example folders (opt-in)

EXAMPLES = os.environ.get("HDI_CML_EXAMPLES")
EXPECTED = {  # cml-examples/README.md: L x W x T mm, rails, walls, load gf, rpm, radius m, skew deg, speed m/s
    "tfc3": ((0.85, 0.70, 0.23), 8, 4, 0.8, 10000, 0.027, 5.5, 28.27),
    "flying-td-model1": ((0.8435, 0.70, 0.23), 23, 28, 3.7, 5400, 0.027, 0.943, 15.27),
    "femto-public": ((0.85, 0.70, 0.23), 6, 0, 2.0, 14.3239, 10.0, 0.0, 15.0),
}


@pytest.mark.skipif(not EXAMPLES, reason="set HDI_CML_EXAMPLES=/path/to/cml-examples to read the real files")
def test_cml_example_folders():
    """cml-examples/README.md values; doc §6 (tfc3 worked example); femto-public's CML map
    equals the JSON slider's."""
    for name, (size, n_rails, n_walls, load_gf, rpm, radius, skew, speed) in EXPECTED.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CMLWarning)
            s, rail, run = read_cml(Path(EXAMPLES) / name)
        assert s.name == name
        assert (s.length_m / MM, s.width_m / MM, s.thickness_m / MM) == pytest.approx(size, rel=1e-12)
        assert (len(rail.rails), len(rail.walls)) == (n_rails, n_walls)
        assert s.conditions.load_gf == pytest.approx(load_gf, rel=1e-9)
        assert run.first_case()[:3] == pytest.approx((radius, skew, rpm), rel=1e-5)  # README rounds
        assert s.conditions.speed_m_s == pytest.approx(speed, abs=0.01) and s.conditions.slip == "fk"
        X, Y = np.meshgrid(np.linspace(0, s.length_m, 101), np.linspace(0, s.width_m, 81))
        assert np.isfinite(s.recess(X, Y)).all()
    with pytest.warns(CMLWarning, match="SBL_params"):
        flying = read_cml(Path(EXAMPLES) / "flying-td-model1")
    assert flying[0].conditions.imf_a_j == 1e-19
    assert sum(r.is_ramp for r in flying[1].rails) == 2 and flying[2].extra_sections
    # femto-public: the CML files and the JSON slider describe the same surface
    cml, json_slider = slider_from_cml(Path(EXAMPLES) / "femto-public"), load_slider("femto-public")
    X, Y = off_edge_grid(json_slider.length_m, json_slider.width_m, 57)
    np.testing.assert_allclose(cml.recess(X, Y), json_slider.recess(X, Y), rtol=1e-12, atol=0)
    assert cml.pivot_m == pytest.approx(json_slider.pivot_m) and cml.transducer_m == pytest.approx(
        json_slider.transducer_m)
    assert cml.conditions.mean_free_path_m == pytest.approx(63.5e-9)  # standard_air 0
    # tfc3, doc §6.1: (0.80, 0.35) mm -> about -8.3 nm; POI 1 gives 0.62 nm at the start attitude
    tfc3, _, run = read_cml(Path(EXAMPLES) / "tfc3")
    d = tfc3.recess(np.array([0.80, 0.83, 0.75]) * MM, np.full(3, 0.35 * MM)) / NM
    assert d == pytest.approx([-8.32, -6.38, 8.77], abs=0.01)
    h_poi1 = run.hm_m / NM + run.pitch_rad * (0.85 - 0.83) * MM / NM + d[1]
    assert h_poi1 == pytest.approx(0.62, abs=0.01)
    assert tfc3.pivot_m == pytest.approx((0.488 * MM, 0.35 * MM))
    assert tfc3.conditions.mean_free_path_m == pytest.approx(68.6e-9, abs=0.05e-9)  # standard air


def test_saved_pois_lie_on_the_transducer_pad(tmp_path):
    """CML reports a POI's height with the local depth: the POIs save_cml writes must lie
    on the pad of the transducer (the slider's own recess map there equals the transducer's),
    not at x = L in the recess behind it (they read ~1.5 um there before).  Reference: the
    femto-public pad, whose trailing edge is x = 0.845 mm, y = 0.25 .. 0.45 mm."""
    from physics import save_cml

    s = load_slider()
    rail = read_rail(save_cml(s, tmp_path / "c") / "rail.dat")
    x, y = np.array(rail.pois_m).T
    assert (x[0], y[0]) == pytest.approx(s.transducer_m)
    np.testing.assert_allclose(s.recess(x, y), s.recess(np.array(x[0]), np.array(y[0])), atol=1e-15)
    np.testing.assert_allclose(x[1:] * 1e3, 0.845, atol=1e-6)
    np.testing.assert_allclose(np.sort(y[1:]) * 1e3, [0.25, 0.35, 0.45], atol=1e-6)
