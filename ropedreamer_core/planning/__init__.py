"""Model-predictive control of the rope with a trained forecaster (core: no ROS).

- :mod:`.cost`: plan scores (mean point distance to a goal rope, action and Gauss-code terms);
- :mod:`.cem`: the CEM planner over batched forecasts, warm-started, time-budgeted;
- :mod:`.policies`: controllers for the closed loop (MPC, oracle, greedy, random, "no change");
- :mod:`.evaluation`: ``ropedreamer plan-eval``, the closed loop in the project's simulator.
"""
