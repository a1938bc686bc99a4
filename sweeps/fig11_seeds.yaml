name: fig11_seeds
description: >
  Output MPC under wind (Fig 11) over 50 noise seeds: how often the fast tuning brings the error back
  below 1 cm inside the 1 s gust and the 5 s wind (the acceptance pinned for seed 0).
base: paper/fig11_output_mpc
repeat: 50
