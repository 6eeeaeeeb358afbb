"""The ROS 2 layer: message <-> numpy conversions, node helpers, the nodes and bag tools."""
