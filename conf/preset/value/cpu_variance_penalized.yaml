# preset=cpu with the variance-penalised target: the 4 x 4 VP grid (value.grid_size; the authors' 20 x 20 costs
# ~15x the update on a CPU), its fidelity to the exact 20 x 20 grid measured in results/ablation/README.md.
grid_size: 4
