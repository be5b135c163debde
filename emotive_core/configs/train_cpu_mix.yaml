# emotive-train on the sensor-like synthetic mix (issue 13 part 1): driving and layered scenes,
# per-sequence sensor noise and event rates, sensor sizes 240 x 180 to 1280 x 720, trained at
# 96 x 128 crops so the model sees real sensor pixel scales. Model, optimiser and loss as
# train_cpu_small (the shipped default); only the data section differs.
#
# Data (60 sequences x 10 samples, half driving / half layered; 60 / 20 / 20 % by sequence):
#   emotive-generate out/data/mix --family mix --noise sensor --sensor-size random --sequences 60 --samples-per-seq 10 --seed 0
# Training (the uniform / spatial baselines: the same command plus --set model.variant=uniform|spatial):
#   emotive-train --config train_cpu_mix --data out/data/mix --out out/train/emotive_mix --max-minutes 90
#
# Cost on the 2-core machine: rendering dominates generation (about 0.03 s per frame at 240 x 180,
# 0.15 to 0.45 s at 640 x 480, 1000 frames per second of sequence); budget hours for the
# 1280 x 720 quarter, or generate it on a bigger machine. Training costs the same per step as
# train_cpu_small (same crop size); validation runs on full frames (val_samples kept small).
# Run to 2,000 steps on 60 x 10 samples at 180 x 240 (2026-12-23): it does not read real motion, and
# `--set data.augment.pan=16 --set data.augment.vflip=0.5` (label-exact random pans: no scene prior
# to learn) makes its flow follow pans along x but not yet y at 2,000-3,500 steps; check a model with
# scripts/pan_gain.py before any real-recording table (docs/unlabelled.md, "A scene prior, not matching").
# Smoke run only (2026-12-15, 2-core machine at load ~9, 1 thread): 6 x 4 samples generated at 240 x 180
# (--family mix --noise sensor --sensor-size fixed --height 180 --width 240 --hfov-deg 70, 121 s),
# --steps 200: 341 s (1.7 s / step); mean loss over steps 1-40 / 121-160 / 161-200: 106 / 71 / 83,
# L_mid 0.83 / 0.06 / 0.05, train EPE 7.2 / 5.9 / 6.6 px; val EPE 4.68 px on 2 samples (zero flow 5.17).

model:
  variant: emotive
  # paper values (supplementary / ablations)
  num_bins: 7
  kymo_bins: 120
  num_anchors: 6
  degree: 3
  num_ctrl: 5
  corr_radius: 4
  corr_levels: 2
  iters: 6
  # feature dims halved from RAFT / E-RAFT's (paper configuration: 64/96/128, 256, 128, 128)
  encoder_dims: [32, 48, 64]
  feature_dim: 128
  hidden_dim: 64
  context_dim: 64
  temporal_encoder_dims: [16, 24, 32]
  temporal_dim: 64
  corr_dims: [128, 96]
  temporal_corr_dims: [64, 32]
  ctrl_dims: [64, 32]
  head_dim: 128
  context_norm: instance  # batch norm with batch 2 is noisy (choice)
  # Motion in depth (sec. 3.3.1 / 3.4); the paper's values are ModelConfig's defaults (T = 1, no eps).
  # Sec. 3.3.1 softmax(D_s / T): T = 16 keeps the weights near 1; the paper's T = 1 breaks the linear
  # precision a derivative ratio needs (least-squares floor 4.15x M = 1's log-mid, 0.29x at T = 16).
  density_temperature: 16
  # Alg. 1 regulariser px^2 (paper: none): M -> 1 where the motion is under ~sqrt(eps) px; chosen on
  # the val split (scripts/mid_eps_sweep.py: 1e-4 -> 852, 3 -> 452 on a model trained without it).
  mid_eps: 3.0

optim:
  steps: 2000  # the OneCycle length (paper: 60,000 iterations on GPUs); match it to the budget (see top)
  lr: 4.0e-4  # paper silent: RAFT's first-stage peak lr; a short schedule favours the higher end
  weight_decay: 1.0e-4  # paper silent: RAFT
  eps: 1.0e-8
  pct_start: 0.05
  anneal_strategy: linear
  clip_grad_norm: 1.0  # RAFT

loss:
  gamma: 0.8  # paper silent: RAFT
  lambda_t: 1.0e-7  # section 3.5
  intermediate: true  # supervise T(tau) at the generator's taus 0.25 / 0.5 / 0.75 too
  # Sec. 3.5 sums L_flow + L_depth (weight 1): an L1 on M (errors ~0.1) is then too weak to learn M in
  # 2,000 steps (log-mid 2.4x M = 1's); 20 with the motion weights below balances it.
  mid_weight: 20
  # our option (paper: unweighted): M terms x min(1, motion / 1 px); caps the per-pixel gradient of the
  # derivative ratio, which at mid_weight 20 swamped the flow term (grad norm 900 vs spatial's 30)
  mid_min_motion: 1.0
  view_weight: 0  # our per-view term: no measurable gain at 4, slower flow at 20 (MODEL_CARD.md)

data:
  root: null  # --data
  train_split: train
  val_split: val
  batch_size: 2  # per process
  num_workers: 1  # one loader process beside one compute thread on 2 cores
  val_samples: 8  # full frames up to 1280 x 720 on a CPU
  augment:
    crop: [96, 128]  # crops of 240 x 180 .. 1280 x 720 frames: real pixel scales at train_cpu_small's cost
    crop_min_events: 200  # redraw crops of still regions (up to 8 offsets)
    hflip: 0.5
    vflip: 0.0  # driving scenes: the ground stays at the bottom
  # data made with: emotive-generate out/data/mix --family mix --noise sensor --sensor-size random --sequences 60 --samples-per-seq 10 --seed 0

run:
  seed: 0
  checkpoint_every: 250
  val_every: 500
  log_every: 10
  iters: null  # model.iters
  threads: 1
