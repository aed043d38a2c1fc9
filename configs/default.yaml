# LightningCLI config of one surrogate member:  python train.py fit --config configs/default.yaml
# (plain `python train.py` trains the whole ensemble with this config, one seed per member).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 300
  check_val_every_n_epoch: 10
  log_every_n_steps: 10
  default_root_dir: runs/fit
  enable_model_summary: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val_loss
        mode: min
        save_top_k: 1
        save_last: false
        filename: "best-{epoch:04d}-{val_loss:.5f}"
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val_loss
        mode: min
        patience: 10          # validation checks, i.e. 10 x check_val_every_n_epoch epochs
model:
  hidden: 64
  layers: 3
  activation: silu
  lr: 0.002
  weight_decay: 1.0e-04
  stability_weight: 0.3
  target_weights: null
  scheduler: cosine
  landmark_hidden: 32     # the landmark head: log design -> onset / end (TP, d*)
  landmark_layers: 2
  landmark_weight: 1.0
  landmark_degree: 2      # the landmark head's polynomial baseline in the log design, its highest degree (0: MLP only; with enough designs the degree is chosen by cross-validation up to this cap: 4 made the trained onset 2x worse here)
data:
  path: datasets/femto-small
  batch_size: 256
  val_fraction: 0.15
  test_fraction: 0.15
  seed: 0                 # the design split; the ensemble varies seed_everything, not this
  num_workers: 0
  max_designs: null
  designs: null           # only these design ids (an active learner's selection)
  val_seed: null          # other validation designs (the ensemble gives member K val_seed K)
  boundary_data: datasets/femto-boundaries  # onsets and ends of 512 more designs for the landmark head (null: none)
  # the fold law d* - d*_A = sum_k a_k (TP_A - TP)^(k/2), k = 1..4, over the whole stable flying branch
  # (band 1 of the onset's TP): it fits femto-small's traced branches to 0.009 nm, and a quadratic in the
  # log design predicts it to 0.002 nm leave-one-out (the six-parameter set keeps 2 terms within 15 %:
  # its d* has kinks at low TP where the minimum changes corners)
  fold_law_terms: 4
  fold_law_band: 1.0
