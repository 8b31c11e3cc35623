# preset=paper with the variance-penalised target: 400 uniformly sampled actions, the paper text's wording
# (value.grid_size=20, the default, draws 20 x 20 of them each update).
actions: sample
