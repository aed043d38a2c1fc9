# Default design space of the shipped dataset datasets/femto-small (see its README.md).
# Regenerate:  python -m physics dataset datasets/femto-small.yaml
name: femto-small
slider: femto-public
parameters:
  tp_nm: [0.0, 45.0]        # traced by pseudo-arclength continuation
  lube_nm: [0.8, 1.2]       # lubricant thickness t
  steepness: [0.8, 1.25]    # protrusion width scale: I = 0.8, B = 1.0, J = 1.25
samples: 32
sampler: sobol
seed: 0
grid: {nx: 81, ny: 61}      # solver grid (fold TP within ~0.1 nm of the default 161 x 121)
