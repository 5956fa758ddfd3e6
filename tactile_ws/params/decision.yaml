# The sequential-decision node (sequential_decision decision_node, node name 'decision').
# Every parameter is described by `ros2 param describe`-style descriptions in the node
# and in docs/sequential_decision.md; policy parameters can be changed live with
# `ros2 param set /decision NAME VALUE`.
decision:
  ros__parameters:
    policy: fused                 # fused (default: benchmarks/policies.py's best) | paper | active
    quantities: [position, orientation]
    threshold.position: 1.5       # paper policy: tap entropy, nats (mm); benchmarks/policies.py
    threshold.orientation: 4.0    # nats (deg)               recommends these for demo.sh's MDNs
    threshold.curvature: 0.0      # nats (LROC); used only when chosen
    fused_threshold.position: 2.0     # fused/active: posterior entropy, nats (mm): +0.5 nat
    fused_threshold.orientation: 4.5  # nats (deg)
    fused_threshold.curvature: 0.5
    max_taps: 6
    retap_region_mm: 8.0          # re-taps within +/- this of the start, across the ridge
    retap_region_deg: 45.0        # and +/- this of its yaw
    trusted_range_mm: 8.0         # fused/active: re-tap where the next tap is likely within +/- this of the crest
    active_region_mm: 15.0        # active: chooses among moves within +/- this of the start, across the ridge
    flat_outcome: true            # end as 'flat' (nothing to localise, accepted, no position) ...
    flat_threshold: 0.95          # ... when P(flat surface) >= this
    trust_risk: 0.01              # fused/active: accept only where held-out taps were wrong at most this often (the map's trust section)
    tap_timeout_s: 30.0
    prediction_timeout_s: 3.0
    retry_delay_s: 1.0
    max_tap_retries: 2
    tap_depth: 0.004              # m below the crest (paper)
    approach_height: 0.001        # m above the crest (paper)
    episode_source: random        # random (simulation) | current (the rig: start where the robot is)
    ambiguity_map: ''             # the active policy's map (written next to the trained models)
    predictor_status_topic: /predictor/status  # ~/start is refused while it says models_loaded false
    bridge_status_topic: /bridge/status        # no episode starts while it says not connected
    tracker_status_topic: /tracker/status      # ... or the tracker counts no camera frames
    fault_wait_s: 300.0           # wait this long for a missing robot/camera/predictor, then give up
    status_silence_s: 5.0         # a node whose ~/status is silent this long is missing
