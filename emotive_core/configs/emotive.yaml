# EMoTive, the paper's configuration (density-aware knots and weights).
variant: emotive
num_bins: 7
kymo_bins: 120
kymo_sigma: 10.0  # bins: the paper's sigma = 10 (docs/fidelity.md)
num_anchors: 6
degree: 3
num_ctrl: 5
corr_radius: 4
corr_levels: 2
iters: 6
temporal_offset: centres  # lookup at the motion between the block centres (eq. 4)
first_block: exclude  # key sub-blocks among 2..N_a: sub-block 1 has no volume (docs/fidelity.md)
