# colson qsm-a among varied crowds (shipped as qsm-a-crowd, beyond the paper): the UTD-6 CPU recipe
# (qsm-a-cpu-utd6.yaml) with its 128 training environments split into 16 crowds of eight rows each: 5, 10, 15 and
# 20 pedestrians, ORCA and social force, visible and invisible, on circle crossing; validation plays the first
# 50 val cases of each crowd (800 episodes) every 1,000 episodes. docs/decisions/024-crowd-policy.md.
base: qsm-a-cpu-utd6.yaml
val_every_episodes: 1000
val_episodes: 50
crowds:
  - {envs: 8, num_humans: 5, human_model: orca, robot_visible: true}
  - {envs: 8, num_humans: 5, human_model: orca, robot_visible: false}
  - {envs: 8, num_humans: 5, human_model: sf, robot_visible: true}
  - {envs: 8, num_humans: 5, human_model: sf, robot_visible: false}
  - {envs: 8, num_humans: 10, human_model: orca, robot_visible: true}
  - {envs: 8, num_humans: 10, human_model: orca, robot_visible: false}
  - {envs: 8, num_humans: 10, human_model: sf, robot_visible: true}
  - {envs: 8, num_humans: 10, human_model: sf, robot_visible: false}
  - {envs: 8, num_humans: 15, human_model: orca, robot_visible: true}
  - {envs: 8, num_humans: 15, human_model: orca, robot_visible: false}
  - {envs: 8, num_humans: 15, human_model: sf, robot_visible: true}
  - {envs: 8, num_humans: 15, human_model: sf, robot_visible: false}
  - {envs: 8, num_humans: 20, human_model: orca, robot_visible: true}
  - {envs: 8, num_humans: 20, human_model: orca, robot_visible: false}
  - {envs: 8, num_humans: 20, human_model: sf, robot_visible: true}
  - {envs: 8, num_humans: 20, human_model: sf, robot_visible: false}
