# Parameters of the RopeDreamer node set (ros2 launch ropedreamer_ros ropedreamer.launch.py) at their
# defaults, written by tools/write_ros_config.py from ropedreamer_core/node_settings.py (edit them there).
# `ros2 param describe /rope_sim <name>` shows each one's description and range; a bad value
# stops the node with one line, a misspelt name is logged with the closest known one.
rope_sim:
  ros__parameters:
    segments: 70            # rope segments L
    link_length_m: 0.01     # segment length [m]
    seed: 0                 # picks the held segment when grasp_segment is -1
    grasp_segment: -1       # segment held at start; -1: random from seed
    regrasp: false          # a plan on another segment re-grasps (else it is refused) (runtime)
    state_rate_hz: 2.0      # rope/state republished at this rate [Hz] (runtime)
    max_step_m: 0.1         # longest accepted action displacement [m] (runtime)
    max_plan_actions: 1000  # longest accepted plan [actions] (runtime)
    plan_policy: preempt    # preempt: the newest plan wins; queue: plans run in arrival order (preempt or queue)
    queue_depth: 4          # plans waiting while one executes (plan_policy queue)
    frame_id: world         # frame of rope/state
rope_predictor:
  ros__parameters:
    checkpoint: ""          # a best.pt from `ropedreamer train`; empty: the shipped checkpoint
    horizon: 50             # forecast steps per plan (a longer plan is cut) (runtime)
    warmup: 5               # observed steps filtered into the latent state
    max_step_m: 0.1         # longest accepted action displacement [m] (runtime)
    max_plan_actions: 1000  # longest accepted plan [actions] (runtime)
    rope_input: auto        # how ropes are taken: auto (L points one link length +-1% apart as they are, any other rope through the perception front end: resampled by arc length, settled over perception_frames, renumbered), exact (L points within link_tolerance, else refused) or perception (every rope through the front end) (auto or exact or perception)
    length_tolerance: 0.15  # relative rope-length difference accepted from a perception system's rope
    perception_frames: 2    # frames of one settled rope that make a perceived rope a state
    link_tolerance: 0.1     # relative link-length error accepted in rope/state (rope_input exact) (runtime)
    stale_after_s: 5.0      # warn when the newest state is older than this at a plan [s] (runtime)
    inference: fast         # forecast path: fast (native kernel, fp16 weights, within 0.5 mm) or eager (fp32 PyTorch reference) (fast or eager)
    threads: 2              # inference threads (the fast kernel runs RopeDreamer-Res's two chains on 2)
    frame_id: world         # frame of the forecast markers
    spread_samples: 0       # after each forecast, draw this many from the model's prior and publish each step's per-point 90% radius on rope/forecast/spread (calibrated when the checkpoint carries a calibration; 0: off)
rope_recorder:
  ros__parameters:
    output_dir: ""       # bag directory to create; empty: rope_<date>_<time>
    flush_period_s: 1.0  # the bag is made durable this often [s] (what a kill -9 can lose)
rope_planner:
  ros__parameters:
    checkpoint: ""          # a best.pt from `ropedreamer train`; empty: the shipped checkpoint
    samples: 256            # CEM samples per round
    horizon: 10             # planned actions
    iterations: 3           # CEM rounds at most
    time_budget_s: 0.2      # wall time per replanning step [s]
    seed: 0                 # sampling seed
    spread_weight: 0.0      # risk: cost per metre of forecast spread (> 0 averse, < 0 exploring, 0 off)
    spread_samples: 4       # prior samples per re-ranked candidate (spread_weight not 0)
    goal_tolerance_m: 0.02  # RMSE to the goal that counts as reached [m] (runtime)
    max_actions: 100        # actions per goal before giving up (runtime)
    publish: first          # what to publish per decision (first or whole) (runtime)
    plan_timeout_s: 5.0     # replan when no row of the plan executed for this long [s] (runtime)
    warmup: 5               # observed steps filtered into the model's state
    rope_input: auto        # how ropes are taken: auto (L points one link length +-1% apart as they are, any other rope through the perception front end: resampled by arc length, settled over perception_frames, renumbered), exact (L points within link_tolerance, else refused) or perception (every rope through the front end) (auto or exact or perception)
    length_tolerance: 0.15  # relative rope-length difference accepted from a perception system's rope
    perception_frames: 2    # frames of one settled rope that make a perceived rope a state
    link_tolerance: 0.1     # relative link-length error accepted in states and goals (rope_input exact)
    threads: 2              # inference threads
    frame_id: world         # frame of the plan markers
