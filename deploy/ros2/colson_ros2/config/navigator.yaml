# ros2 run colson_ros2 colson_navigator --ros-args --params-file config/navigator.yaml
colson_navigator:
  ros__parameters:
    policy: qsm-a              # shipped name (qsm-a, qsm) or path of a .safetensors checkpoint
    v_pref: 1.0                # m/s, bound of the commanded speed
    wall_weight: 0.0           # wall guidance (0 = off); give walls below or on walls_topic
    companion_weight: 0.0      # companion guidance (0 = off); needs companion_topic
    period: 0.25               # s, the simulator's dt
    stale_timeout: 0.5         # s, older odometry/pedestrians stop the robot
    goal_tolerance: 0.3        # m
    max_pedestrian_speed: 2.0  # m/s, matching gate of the velocity estimate
    align_to_goal: true
    seed: 0
    torch_threads: 1
    guided_sampler: compiled   # compiled (~3 ms per guided action) or torch (autograd, ~90 ms)
    guidance_samples: 1        # guided chains per action, the lowest-cost one executed
    world_frame: odom          # every input's frame_id must be this ("" accepts any)
    # walls: [-1.0, -3.0, -1.0, 3.0, 1.0, -3.0, 1.0, 3.0]  # static segments x1 y1 x2 y2 ..., world frame
    odom_topic: odom
    pedestrians_topic: pedestrians
    goal_topic: goal_pose
    walls_topic: walls
    companion_topic: companion_target
    cmd_vel_topic: cmd_vel
    status_topic: "~/status"   # std_msgs/String, latched: "ok" or why the robot stands (see the README)
