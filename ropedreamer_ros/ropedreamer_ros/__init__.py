"""ROS 2 Jazzy adapters of ropedreamer_core: message <-> array translation and node wiring only."""
