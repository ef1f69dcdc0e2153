"""ROS 2 message payloads of the rope topics as CDR bytes <-> numpy arrays (no ROS import)."""
