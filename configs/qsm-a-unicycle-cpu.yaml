# colson qsm-a CPU training of a differential-drive (unicycle) robot: the shipped qsm-a recipe
# (configs/qsm-a-cpu.yaml) with CrowdNav's unicycle kinematics: speed in [0, v_pref] and a heading change of at
# most max_rotation (pi/4) per 0.25 s step; the policy ships as qsm-a-unicycle.
base: qsm-a-cpu.yaml
sim:
  kinematics: unicycle
