# The paper's optimiser: Adam, [beta1, beta2, eps] = [0.9, 0.999, 1e-8], initial learning rate 1e-3.
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
betas: [0.9, 0.999]
eps: 1.0e-8
weight_decay: 0.0
