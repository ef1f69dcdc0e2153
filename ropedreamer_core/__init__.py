"""RopeDreamer core library: rope simulation, datasets, representation, models, evaluation.

This package never imports ROS; the ``ropedreamer_ros`` package wraps it.
"""

__version__ = "0.1.0"
