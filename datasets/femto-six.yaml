# Six-parameter traced dataset of femto-public on a rotating disk: the branches (flying,
# contact up and down) of 256 designs of femto-six-boundaries' space, for the surrogate's
# branch network; the landmark head trains on the 256 designs of femto-six-boundaries.
# See datasets/femto-six/README.md.  Regenerate:  python -m physics dataset datasets/femto-six.yaml
name: femto-six
slider: femto-public
parameters:
  tp_nm: [0.0, 50.0]
  lube_nm: [0.8, 1.2]
  steepness: [0.8, 1.25]
  sigma_nm: [0.55, 0.75]
  adhesion_energy_j_m2: [0.10, 0.18]
  load_gf: [1.6, 2.2]
  radius_mm: [17.0, 24.0]
  rpm: 7200.0
  skew_deg:
    radius_mm: [17.0, 20.5, 24.0]
    skew_deg: [-6.0, 2.0, 10.0]
samples: 256
sampler: sobol
seed: 3
grid: {nx: 81, ny: 61}
