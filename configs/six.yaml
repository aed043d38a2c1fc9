# The six-parameter surrogate (femto-six traces + femto-six-boundaries): python train.py --config configs/six.yaml
# (plain `python train.py` trains the whole ensemble with this config, one seed per member).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 300         # 256 traced designs: as many steps as 600 epochs of 128
  # No early stopping, and the final weights: validation loss is mostly the stability BCE, which
  # rises as the logits sharpen while every validation MAE still falls, so it stopped members at
  # epochs 99-279 of the 600-epoch cosine schedule, at a high learning rate, with offsets the
  # annealing removes (128 designs and the label fix of surrogate.data, member 2 on its own validation designs: roll 2.57 -> 0.23 urad,
  # stable flying d* 0.093 -> 0.045 nm, the stable state at even TPs 0.072 -> 0.035 nm).
  check_val_every_n_epoch: 10
  log_every_n_steps: 10
  default_root_dir: runs/fit
  enable_model_summary: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: null     # the final weights, the cosine schedule run to its end: no early stopping (above)
        save_top_k: 1
        filename: "final-{epoch:04d}"
model:
  hidden: 256             # wider than the 2-D default: 64 x 3 underfits six parameters (TP off 0.5-1 nm at the training designs' own positions; stable state at even TPs 0.17 nm, 128 x 4: 0.13, 256 x 4: 0.10, 512 x 4: 0.095 at 3x the prediction cost)
  layers: 4
  activation: silu
  lr: 0.002
  weight_decay: 1.0e-04
  stability_weight: 0.3
  target_weights: null
  scheduler: cosine
  landmark_hidden: 32     # the landmark head: log design -> onset / end (TP, d*)
  landmark_layers: 2
  landmark_weight: 1.0
  landmark_degree: 4      # the cap: each landmark's degree is chosen by cross-validation (the onset TP: quartic, 210 terms from ~360 training designs, held-out 0.023 nm alone; cubic 0.046, quadratic 0.25)
data:
  path: datasets/femto-six
  batch_size: 256
  val_fraction: 0.15
  test_fraction: 0.15
  seed: 0                 # the design split; the ensemble varies seed_everything, not this
  num_workers: 0
  max_designs: null
  designs: null           # only these design ids (an active learner's selection)
  val_seed: null          # other validation designs (the ensemble gives member K val_seed K)
  boundary_data: datasets/femto-six-boundaries  # onsets and ends of 256 designs for the landmark head (null: none)
  # the fold law: two terms within 15 % of the onset (not four over the whole branch, as configs/default.yaml:
  # d*(TP) has kinks at low TP here, where the minimum changes trailing-edge corners; docs/surrogate.md)
  fold_law_terms: 2
  fold_law_band: 0.15
