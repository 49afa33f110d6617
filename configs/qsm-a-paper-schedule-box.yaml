# colson qsm-a on the paper's schedule (qsm-a-paper-schedule.yaml) and on the box robot (|v_x|, |v_y| <= v_pref,
# docs/decisions/025-holonomic-limit.md): the two changes that each took time off on val, together.
base: qsm-a-paper-schedule.yaml
sim:
  holonomic_limit: box
