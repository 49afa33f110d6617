# colson dipo CPU training with the paper's plain action-gradient step: configs/dipo-cpu.yaml with one change,
# params.action_optimizer: ascent (a~ <- a~ + action_lr grad_a min Q, the clipped gradient unnormalised) in place of
# the DIPO code's Adam over the actions, whose runs stalled into timeouts (docs/DESIGN.md, "Baselines").
base: dipo-cpu.yaml
params:
  action_optimizer: ascent
