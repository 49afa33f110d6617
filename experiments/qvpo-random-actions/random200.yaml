# the control, with 200 episodes of uniform random actions stored after the warm starts
base: control.yaml
random_episodes: 200
