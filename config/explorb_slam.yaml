# utility_server fed by the paper authors' ExplORB-SLAM: its vertex_list / edge_list arrays
# remapped onto pose_graph/vertices and pose_graph/edges, e.g.
#   utility_server --ros-args --params-file config/explorb_slam.yaml \
#     -r pose_graph/vertices:=/<node>/vertex_list -r pose_graph/edges:=/<node>/edge_list
# (<node>: the name of your ExplORB-SLAM node). Every other parameter keeps its
# default (config/utility_server.yaml lists them all).
/**:
  ros__parameters:
    graph_layout: 'explorb_slam'
