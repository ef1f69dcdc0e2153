# Parameters of the RopeDreamer node set (ros2 launch ropedreamer_ros ropedreamer.launch.py).
# `ros2 param describe /rope_sim <name>` shows each one's description and range; a bad value
# stops the node with one line, a misspelt name is logged with the closest known one.
rope_sim:
  ros__parameters:
    segments: 70            # rope segments L
    link_length_m: 0.01     # [m]
    seed: 0                 # picks the held segment when grasp_segment is -1
    grasp_segment: -1       # held at start (published on rope/held_segment, latched)
    regrasp: false          # true: a plan on another segment re-grasps; false: it is refused
    state_rate_hz: 2.0      # rope/state republished at this rate [Hz] (runtime)
    max_step_m: 0.1         # longest accepted action displacement [m] (runtime)
    max_plan_actions: 1000  # longest accepted plan (runtime)
    plan_policy: preempt    # preempt: the newest plan wins after the current action; queue: arrival order
    queue_depth: 4          # plans waiting while one executes (plan_policy queue)
    frame_id: world
rope_predictor:
  ros__parameters:
    checkpoint: ""          # a best.pt from `ropedreamer train`; empty: the shipped checkpoint
    horizon: 50             # forecast steps per plan (runtime)
    warmup: 5               # observed steps filtered into the latent state
    max_step_m: 0.1         # (runtime)
    max_plan_actions: 1000  # (runtime)
    link_tolerance: 0.1     # relative link-length error accepted in rope/state (runtime)
    stale_after_s: 5.0      # warn when the newest state is older at a plan [s] (runtime)
    inference: fast         # fast (native kernel, within 0.5 mm) or eager (fp32 reference)
    threads: 2              # inference threads (the fast kernel runs two chains on 2)
    frame_id: world
rope_recorder:
  ros__parameters:
    output_dir: ""          # bag directory to create; default rope_<date>_<time>
    flush_period_s: 1.0     # bag made durable this often [s]: what a kill -9 can lose
rope_planner:
  ros__parameters:
    checkpoint: ""          # empty: the shipped checkpoint
    samples: 256            # CEM samples per round
    horizon: 10             # planned actions
    iterations: 3           # CEM rounds at most
    time_budget_s: 0.2      # per replanning step [s]
    goal_tolerance_m: 0.02  # RMSE to the goal that counts as reached (runtime)
    max_actions: 100        # per goal (runtime)
    publish: first          # first (replan after every action) or whole (runtime)
    warmup: 5
    link_tolerance: 0.1
    threads: 2
    seed: 0
    frame_id: world
