# colson qsm-a on the box robot (the paper's likely one): the UTD-6 CPU recipe (qsm-a-cpu-utd6.yaml) with holonomic
# velocities bounded to |v_x|, |v_y| <= v_pref each instead of |v| <= v_pref, as a CrowdNav robot executes the
# sampler's action box scaled linearly (up to sqrt(2) v_pref on a diagonal). docs/decisions/025-holonomic-limit.md.
base: qsm-a-cpu-utd6.yaml
sim:
  holonomic_limit: box
