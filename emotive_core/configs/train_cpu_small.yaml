# emotive-train: a model small enough to train in about an hour on a 2-core CPU.
#
# Data (1,200 samples at 96 x 128; 60 / 20 / 20 % of the sequences for train / val / test):
#   emotive-generate out/data/synth96x128 --sequences 60 --samples-per-seq 20 --height 96 --width 128 --seed 0
# Training (the uniform / spatial baselines: the same command plus --set model.variant=uniform|spatial):
#   emotive-train --config train_cpu_small --data out/data/synth96x128 --out out/train/emotive --max-minutes 90
#
# Cost on the shared 2-core machine, batch 2 at 96 x 128, 6 refinements, 1 compute thread + 1 loader:
# 1.7 M parameters. With the three variants training side by side (2026-12-14, session 4), emotive and
# uniform ran the 2,000 steps in 33 min (1 s / step), spatial in 22 min; with four runs side by side
# emotive takes about 1.8 s / step, alone about 0.8 s / step.
# OneCycle needs its length up front: on a busier machine pass --steps (about budget / seconds-per-step);
# --max-minutes always stops cleanly and saves. The embedded default model was made this way
# (emotive_core/weights/MODEL_CARD.md).

model:
  variant: emotive
  # paper values (supplementary / ablations)
  num_bins: 7
  kymo_bins: 120
  kymo_sigma: 10.0  # bins: the paper's sigma = 10 (docs/fidelity.md)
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
  # Sec. 3.3.2 / eq. 4: volume n correlates sub-blocks 1 and n, looked up at T(c_n) - T(c_1) (block centres);
  # sub-block 1 (no volume) is never a key sub-block: log-mid 15 % below remap at 2,000 steps (docs/fidelity.md)
  temporal_offset: centres
  first_block: exclude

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
  val_samples: 16
  augment:
    crop: null  # the generated frames are already 96 x 128
    hflip: 0.5
    vflip: 0.0  # driving scenes: the ground stays at the bottom
  # data made with: emotive-generate out/data/synth96x128 --sequences 60 --samples-per-seq 20 --height 96 --width 128 --seed 0

run:
  seed: 0
  checkpoint_every: 250
  val_every: 500
  log_every: 10
  iters: null  # model.iters
  threads: 1
