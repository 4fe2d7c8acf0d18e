# Parameters of graph_opt's utility_server, all of them, at their defaults.
#   utility_server --ros-args --params-file config/utility_server.yaml
# Meaning, units and ranges: docs/utility_server.md. '/**' matches the node in any namespace.
# An integer where a double is declared (node_spacing: 2) is accepted.
/**:
  ros__parameters:
    # --- scoring
    criteria: ['D']                 # one utility column each; the first ranks the candidates
    utility: 'gain'                 # absolute | gain | gain_per_metre
    frame: 'local'                  # local | rotated | adjoint
    spectrum: 'anchored'            # anchored | nonzero

    # --- expected graph of a candidate
    node_spacing: 1.0               # [m] between new vertices along the path
    odometry_scale_with_distance: false
    # FIM of an odometry edge of length node_spacing: 3 (diagonal) or 9 (row-major) values for
    # SE(2) over x, y, theta; 6 or 36 for SE(3) over x, y, z, rx, ry, rz. Default: the paper's
    # constant FIM (its eq. 47).
    odometry_information_se2: [11.11, -3.0, 0.0, -3.0, 6.25, 0.0, 0.0, 0.0, 250.0]
    odometry_information_se3: [11.11, 6.25, 6.25, 250.0, 250.0, 250.0]
    loop_closure_radius: 2.0        # [m]; 0 predicts no loop closures
    loop_closure_min_id_gap: 10     # only vertices this many ids older than the robot's close loops
    loop_closure_max_per_node: 1    # nearest first; 0: every vertex within the radius
    loop_closure_information_se2: [11.11, -3.0, 0.0, -3.0, 6.25, 0.0, 0.0, 0.0, 250.0]
    loop_closure_information_se3: [11.11, 6.25, 6.25, 250.0, 250.0, 250.0]

    # --- slam_toolbox/graph_visualization (markers carry no uncertainty)
    marker_odometry_information: [11.11, -3.0, 0.0, -3.0, 6.25, 0.0, 0.0, 0.0, 250.0]
    marker_loop_closure_information: [11.11, -3.0, 0.0, -3.0, 6.25, 0.0, 0.0, 0.0, 250.0]
    marker_match_tolerance: 0.001   # [m]

    # --- rtabmap/mapGraph
    rtabmap_group: 'SE2'            # SE2 | SE3

    # --- limits: larger messages are refused with a warning
    max_nodes: 200000
    max_edges: 1000000
    max_candidates: 100
    max_points_per_candidate: 10000
    max_new_vertices_per_candidate: 1000  # path length / node_spacing; longer candidates refused
    max_coordinate: 10000000.0      # [m] poses and candidate points beyond +-this refused
    max_information: 1.0e+15        # information entries beyond +-this refused (edges, model)
    max_message_bytes: 67108864     # read-only: larger serialized messages refused undecoded

    # --- outputs and plumbing
    map_frame: 'map'                # the graph's frame: candidates in another frame are refused
    frame_id: 'map'                 # deprecated alias of map_frame
    graph_layout: 'labelled'        # labelled | explorb_slam (the paper authors' vertex/edge lists)
    repair_information: false       # true: indefinite edge information made PSD and counted
    # read-only: automatic (hears latched and default-QoS publishers) | transient_local |
    # volatile | best_available
    graph_durability: 'automatic'
    max_pending_batches: 10         # read-only: batches waiting to be answered; more drop the oldest
    first_graph_timeout_sec: 10.0   # read-only: [s] batches wait this long for the first graph
    pending_warn_batches: 5         # read-only: diagnostics WARN while this many scorings wait
    warning_throttle_sec: 5.0       # read-only: [s] between repeated warnings, per topic
    diagnostics_period_sec: 1.0     # read-only: [s] between DiagnosticArrays on diagnostics
    counters_log_period_sec: 10.0   # read-only: [s] between INFO logs of the counters; 0: never
