"""rosbag2 MCAP bags of the rope topics: writing (the recorder) and reading (offline replay)."""
