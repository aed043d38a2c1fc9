"""The landmark baseline's fits on held-out designs, the kinks it finds and its kriging (issue 17).

    python benchmarks/landmark_kinks.py [--data datasets/femto-six] [--boundary-data datasets/femto-six-boundaries]
                                        [--degree 4] [--plain-degree 3] [--out docs/kinks]

For every landmark of the six-parameter set (the traced designs and the boundaries-only
designs together, split as the surrogate's training splits them: its test designs held out),
the held-out error of the baseline fitted three ways to the training and validation designs
(:func:`surrogate.landmarks.landmark_baseline`): plain least squares of ``--plain-degree``
(``select=False``, the baseline before the selection: cubic), what the selection keeps among
polynomials with ``--degree`` its cap (the degree, least squares or Huber, and a kink:
``kriging_candidates=False``, the baseline of sessions 17-20), and what it keeps with the
kriging candidates too (the baseline now), with the designs of the S-curve regime (the
contact end at d* > 0) counted apart.
Writes ``end_tp_vs_skew.png``: the end TP less its smooth part (the fit's polynomial) against
the skew, every design -- the V the kink follows -- and ``kinks.json``.  Seconds, no solver.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from surrogate.data import EquilibriumDataModule
from surrogate.landmarks import LANDMARK_LOG, LANDMARKS, baseline_value, design_features, kink_places, landmark_baseline


def _r(x) -> float:
    """Four significant digits (the file does not change with the thread count's rounding)."""
    return float(f"{float(x):.4g}")


def _value(b: dict, z: np.ndarray) -> np.ndarray:
    return baseline_value(z, np.array(b["l_poly"]), b["l_poly_degree"], np.array(b["l_kink_axis"]),
                          np.array(b["l_kink_at"]), np.array(b["l_kink_w"]),
                          tuple(np.array(b[k]) for k in ("l_gp_z", "l_gp_scale", "l_gp_weight")))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="datasets/femto-six")
    ap.add_argument("--boundary-data", default="datasets/femto-six-boundaries")
    ap.add_argument("--degree", type=int, default=4, help="the selection's highest degree (configs/six.yaml: 4)")
    ap.add_argument("--plain-degree", type=int, default=3, help="the plain least squares' degree (before: 3)")
    ap.add_argument("--out", default="docs/kinks")
    a = ap.parse_args(argv)
    dm = EquilibriumDataModule(path=a.data, boundary_data=a.boundary_data, val_fraction=0.15, test_fraction=0.15,
                               seed=0)
    dm.setup()
    nz = dm.normalization
    fit_d, fit_l = (np.concatenate([dm.landmarks[k][i].numpy().astype(np.float64) for k in ("train", "val")])
                    for i in (0, 1))
    test_d, test_l = (t.numpy().astype(np.float64) for t in dm.landmarks["test"])
    l_mean, l_std = np.array(nz["l_mean"]), np.array(nz["l_std"])

    names = list(nz["landmarks"])  # (the data's: its fold law's terms)
    log = np.array([LANDMARK_LOG[LANDMARKS.index(c)] for c in names])

    def nm(v):  # normalized landmarks -> nm
        v = v * l_std + l_mean
        return np.where(log, np.exp(v), v)

    end_ds = names.index("end_min_spacing_nm")
    s_curve = nm(test_l)[:, end_ds] > 0  # the S-curve designs' contact end (d* > 0)
    fits = {"plain": landmark_baseline(fit_d, fit_l, a.plain_degree, select=False),
            "polynomial": landmark_baseline(fit_d, fit_l, a.degree, select=True, kriging_candidates=False),
            "selected": landmark_baseline(fit_d, fit_l, a.degree, select=True)}
    report = {"designs": {"fit": len(fit_d), "held_out": len(test_d), "held_out_s_curve": int(s_curve.sum())},
              "landmarks": {}}
    print(f"{len(fit_d)} designs fitted, {len(test_d)} held out ({int(s_curve.sum())} of them S-curve ends)")
    print("| landmark | plain least squares, mean (max) | selected polynomial, mean (max) | selected with kriging, "
          "mean (max) | selected: S-curve designs aside | fit |")
    print("| --- | --- | --- | --- | --- | --- |")
    places = kink_places(nz["design_inputs"], fits["selected"]["l_kink_axis"], fits["selected"]["l_kink_at"],
                         nz["d_mean"], nz["d_std"])
    for j, name in enumerate(names):
        ok = np.isfinite(test_l[:, j])
        if not ok.any() or np.ptp(nm(fit_l)[np.isfinite(fit_l[:, j]), j]) == 0:
            continue  # (the sweep's ends in TP: constants)
        err = {k: np.abs(nm(_value(b, test_d))[:, j] - nm(test_l)[:, j]) for k, b in fits.items()}
        kink = fits["selected"]["l_fit"][j]
        row = {k: {"mean_nm": _r(e[ok].mean()), "max_nm": _r(e[ok].max())} for k, e in err.items()}
        row["selected_regular"] = {"mean_nm": _r(err["selected"][ok & ~s_curve].mean())}
        if j in places:
            p, at = places[j]
            row["kink"] = {"parameter": p, "at": _r(at)}
            kink = re.sub(r"input \d+ at [-+.\d]+", f"along {p} at {at:.4g}", kink)
        row["fit"] = fits["selected"]["l_fit"][j]
        report["landmarks"][name] = row
        print(f"| {name} | {row['plain']['mean_nm']:.4f} ({row['plain']['max_nm']:.3f}) | "
              f"{row['polynomial']['mean_nm']:.4f} ({row['polynomial']['max_nm']:.3f}) | "
              f"{row['selected']['mean_nm']:.4f} ({row['selected']['max_nm']:.3f}) | "
              f"{row['selected_regular']['mean_nm']:.4f} | {kink} |")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "kinks.json").write_text(json.dumps(report, indent=2))
    skew = _skew(dm)
    if skew is not None:
        _plot(dm, fits["selected"], nm, skew, out / "end_tp_vs_skew.png")


def _skew(dm):
    """Each landmark row's skew (deg): the design parameter itself, or from the radius through the
    design space's skew table; None if the space has neither."""
    lm = dm.landmark_columns
    if "skew_deg" in lm:
        return np.asarray(lm["skew_deg"], float)
    table = dm.meta["design_space"]["parameters"].get("skew_deg")
    if isinstance(table, dict) and "radius_mm" in lm:
        return np.interp(lm["radius_mm"], table["radius_mm"], table["skew_deg"])
    return None


def _plot(dm, b: dict, nm, skew: np.ndarray, path: Path) -> None:
    """End TP less the fit's smooth part against the skew, every design (the landmark table's rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lm, nz = dm.landmark_columns, dm.normalization
    names = nz["design_inputs"]
    z = (design_features(names, np.stack([lm[p] for p in names], 1)) - nz["d_mean"]) / nz["d_std"]
    j = list(nz["landmarks"]).index("end_tp_nm")
    smooth = dict(b, l_kink_w=np.zeros_like(np.array(b["l_kink_w"])))  # the polynomial part alone
    true = np.asarray(lm["end_tp_nm"], float)
    poly = nm(_value(smooth, z))[:, j]
    full = nm(_value(b, z))[:, j]
    s_curve = np.asarray(lm["end_min_spacing_nm"]) > 0
    k = np.argsort(skew)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.scatter(skew[~s_curve], (true - poly)[~s_curve], s=6, label="designs (end TP less the fit's smooth part)")
    ax.scatter(skew[s_curve], (true - poly)[s_curve], s=14, marker="x", color="C3",
               label="S-curve designs (the end at d* > 0): left aside by the Huber fit")
    ax.plot(skew[k], (full - poly)[k], ".", ms=2, color="k", label="the kink term of the fit")
    ax.set_xlabel("skew (deg), from the radius")
    ax.set_ylabel("end TP minus smooth part (nm)")
    ax.set_ylim(-1.5, float(np.nanmax(true - poly)) + 1.0)
    ax.set_title("femto-six: the contact end is V-shaped in the skew", pad=44)
    ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
