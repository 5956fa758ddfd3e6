# Parameters of every node of the graph, keyed by the node names of
# tactile_ws/graph.conf. up.sh passes this file (or --params FILE) to each node.
# Each package documents its parameters in docs/<package>.md; unset ones keep
# their declared defaults.
/**:
  ros__parameters:
    use_sim_time: false
