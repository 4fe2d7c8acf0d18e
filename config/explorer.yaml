# Every parameter of `explorer` at its default (docs/explorer.md explains them).
#   .venv/bin/explorer --ros-args --params-file config/explorer.yaml
# '/**' matches the node in any namespace (-r __ns:=/robot1) and under any name.
/**:
  ros__parameters:
    # How the goal is picked: graph_opt (utility with distance and size) or baseline
    # (explore_lite's potential_scale * distance - gain_scale * size) (one of: baseline,
    # graph_opt)
    rule: 'graph_opt'
    # Cost per metre of travel to a frontier
    potential_scale: 3.0
    # Cost removed per metre of frontier
    gain_scale: 1.0
    # Cost removed for the batch's best normalised graph_opt utility (graph_opt rule)
    utility_scale: 10.0
    # Utility column of candidate_utilities the rule uses; empty: the first criterion (empty
    # or one of: Etilde, T, D, A, E)
    utility_criterion: ''
    # Obstacles are inflated by this [m]
    robot_radius: 0.2
    # Map values at or above this are obstacles; known cells below it are free
    occupied_threshold: 65
    # Frontiers shorter than this are ignored [m] (cells times resolution)
    min_frontier_size: 0.75
    # A frontier's goal is the reachable cell within this of it nearest its centroid [m]
    goal_radius: 0.4
    # Waypoints of candidate paths every this [m]
    path_spacing: 0.5
    # Frontiers are searched and the goal reconsidered this often [Hz] (also at once on
    # arrival, when the goal leaves the frontier, after a blacklisting)
    planner_frequency: 0.25
    # A goal the robot has not come progress_min_distance closer to for this long is
    # blacklisted [s]
    progress_timeout: 30.0
    # Coming this much closer to the goal counts as progress [m]
    progress_min_distance: 0.1
    # The goal is reached within this [m]; a goal still on the frontier once reached is
    # blacklisted
    goal_tolerance: 0.5
    # A frontier whose goal lies within this of a blacklisted goal is skipped [m]
    blacklist_radius: 0.5
    # When only blacklisted frontiers are left, a goal blacklisted on an older map is tried
    # again, at most this many times (0: never)
    blacklist_retries: 1
    # Wait this long for utility_server to answer a batch (and, from start, to be
    # discovered), then decide by the baseline rule (graph_opt rule) [s]
    server_timeout: 5.0
    # Where the robot's position comes from (one of: graph, pose)
    pose_source: 'graph'
    # Frame of map, pose and the pose graph; outputs are stamped in it (non-empty)
    map_frame: 'map'
    # At most this many candidate paths per batch (those of lowest baseline cost)
    max_candidates: 100
    # On explore/resume false, send the robot's current position as goal_pose (stops it)
    stop_on_pause: true
    # nav2's NavigateToPose status (action_msgs/GoalStatusArray): an aborted goal is
    # blacklisted, a succeeded one replans; empty: not watched (read-only)
    navigation_status_topic: 'navigate_to_pose/_action/status'
    # Publish explore/frontiers markers
    visualize: true
    # Status on /diagnostics this often [s] (read-only)
    diagnostics_period: 1.0
