"""The closed loop: the sequential-decision node and its ROS-free core (policies, episode-frame
fusion, ambiguity map, episode runner, metrics); see docs/sequential_decision.md."""
