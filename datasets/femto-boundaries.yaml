# Boundaries-only companion of datasets/femto-small (see its README.md): the same slider,
# grid, TP range and parameter ranges; per design only the onset, the end and the flying
# state at TP = 0, each solved for from a finished neighbour's (mode: boundaries).
# Regenerate:  python -m physics dataset datasets/femto-boundaries.yaml
name: femto-boundaries
slider: femto-public
mode: boundaries
parameters:
  tp_nm: [0.0, 45.0]
  lube_nm: [0.8, 1.2]
  steepness: [0.8, 1.25]
samples: 512
sampler: sobol
seed: 1                     # not femto-small's seed 0: none of its (held-out) designs is repeated here
grid: {nx: 81, ny: 61}
