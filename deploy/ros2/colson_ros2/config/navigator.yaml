# ros2 run colson_ros2 colson_navigator --ros-args --params-file config/navigator.yaml
# (dynamic): may change while the node runs; (configure): only while unconfigured; (start-up): read once.
/**/colson_navigator:  # in any namespace
  ros__parameters:
    autostart: true            # (start-up) configure and activate at start; false under a lifecycle manager
    policy: qsm-a-crowd        # (configure) shipped name (qsm-a-crowd, qsm-a, qsm, qsm-a-unicycle) or the path
                               #   of a .safetensors checkpoint
    v_pref: 1.0                # (dynamic) m/s, bound of the commanded speed
    guidance: ""               # (dynamic) NAME[:WEIGHT] terms, e.g. "wall companion:60"; a bare NAME takes the
                               #   policy's tuned weight (qsm-a-crowd: wall 300, companion 40); "" for none
    guided_sampler: compiled   # (dynamic) compiled (~3 ms per guided action) or torch (autograd, ~90 ms)
    guidance_samples: 1        # (dynamic) guided chains per action, the lowest-cost one executed
    period: 0.25               # (configure) s, the simulator's dt
    stale_timeout: 0.5         # (dynamic) s, older odometry/pedestrians stop the robot
    goal_tolerance: 0.3        # (dynamic) m
    pedestrian_input: pose_array  # (configure) pose_array, or tracks (nav_msgs/Odometry per pedestrian)
    max_pedestrian_speed: 2.0  # (dynamic) m/s, matching gate of the PoseArray velocity estimate
    track_timeout: 1.0         # (dynamic) s, a track not updated for this long is dropped
    align_to_goal: true        # (dynamic) takes effect with the next goal
    seed: 0                    # (configure)
    torch_threads: 1           # (dynamic)
    world_frame: odom          # (dynamic) every input's frame_id must be this ("" accepts any)
    base_frame: base_link      # (dynamic) frame_id of a TwistStamped command
    cmd_vel_stamped: false     # (configure) geometry_msgs/TwistStamped instead of Twist
    goal_durability: transient_local  # (configure) or volatile, for goal publishers that cannot latch
    # walls: [-1.0, -3.0, -1.0, 3.0, 1.0, -3.0, 1.0, 3.0]  # (dynamic) static segments x1 y1 x2 y2 ..., world frame
    odom_topic: odom           # (configure) topics
    pedestrians_topic: pedestrians
    pedestrian_tracks_topic: pedestrian_tracks
    goal_topic: goal_pose
    walls_topic: walls
    companion_topic: companion_target
    cmd_vel_topic: cmd_vel
    status_topic: "~/status"   # (start-up) std_msgs/String, latched: "ok" or why the robot stands
    diagnostics_topic: /diagnostics  # (start-up) diagnostic_msgs/DiagnosticArray
    diagnostics_period: 1.0    # (start-up) s between diagnostics besides those on every change
