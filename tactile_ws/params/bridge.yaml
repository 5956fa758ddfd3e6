# abb_rapid_bridge: bridge_node (node name 'bridge' in tactile_ws/graph.conf) and
# sim_controller. Metres, radians, seconds. Every parameter is described in
# docs/abb_rapid_bridge.md; these are the defaults, written out to edit.
# Use: ros2 run abb_rapid_bridge bridge_node --ros-args --params-file tactile_ws/params/bridge.yaml
bridge:
  ros__parameters:
    controller_ip: 127.0.0.1      # the IRC5's IP on the real rig (e.g. 192.168.125.1)
    port: 5000
    connect_timeout: 2.0
    reply_timeout: 2.0            # non-motion replies; moves: expected time x margin + this
    motion_timeout_margin: 1.5
    reconnect_backoff: [0.5, 5.0] # first and longest delay between reconnect attempts
    # Allowed TCP box in the work frame [xmin, xmax, ymin, ymax, zmin, zmax]:
    # the nine stimuli (x = -0.28 .. 0.28) +/- 50 mm, ridge length +/- 100 mm,
    # from 5 mm above the plate (5 mm below the crest) to 100 mm.
    workspace: [-0.33, 0.33, -0.10, 0.10, 0.005, 0.10]
    max_tilt: 0.0349              # 2 deg from vertical
    yaw_limits: [-1.75, 1.75]     # about +/-100 deg (taps use +/-90)
    max_speed: 0.050              # m/s, any move
    max_angular_speed: 1.5        # rad/s
    default_speed: 0.020          # MoveTo with speed 0
    angular_speed: 1.0            # rad/s, every move
    surface_z: 0.010              # stimulus crest height (tactile_ws/params/sim_scene.yaml)
    clearance: 0.005              # above the crest between taps
    max_depth: 0.005              # deepest indentation a goal may ask (paper: 0.004)
    settle: 0.1                   # s at depth before AT_DEPTH (gel, camera pipeline)
    dwell: 0.25                   # s after AT_DEPTH: 5 frames at 30 Hz plus margin
    tap_speed: 0.010
    travel_speed: 0.020
    set_frames_on_connect: false  # true: send tool and work_object at every connect
    tool: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    work_object: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    frame_id: work
    pose_rate: 10.0

sim_controller:
  ros__parameters:
    port: 5000                    # always on 127.0.0.1
    initial_pose: [0.0, 0.0, 0.030, 0.0]   # x, y, z, theta: 20 mm above stimulus 5 (as sim_camera)
    workspace: [-0.38, 0.38, -0.20, 0.20, 0.003, 0.30]
    sensor_tool: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    linear_speed: 0.020
    angular_speed: 0.5236         # 30 deg/s, as the RAPID module's default v20
    frame_id: work
    moving_rate: 50.0
    idle_rate: 5.0
    info_text: ABB IRB 120 simulated controller, abb_rapid_bridge
    fault:
      refuse_connections: 0
      drop_on_command: 0
      reply_delay: 0.0
      nack_codes: ''
      garbage_codes: ''
      short_reply_codes: ''
