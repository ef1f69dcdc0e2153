"""The decisions of the nodes, fed with events and the time, free of ROS (unit-tested in milliseconds)."""
