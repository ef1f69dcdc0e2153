# Parameters of the RopeDreamer node set (ros2 launch ropedreamer_ros ropedreamer.launch.py).
rope_sim:
  ros__parameters:
    segments: 70            # rope segments L
    link_length_m: 0.01     # [m]
    seed: 0                 # picks the held segment when grasp_segment is -1
    grasp_segment: -1
    state_rate_hz: 2.0      # /rope/state republished at this rate [Hz]
    max_step_m: 0.1         # longest accepted action displacement [m]
    queue_depth: 4          # plans waiting while one executes
    frame_id: world
rope_predictor:
  ros__parameters:
    checkpoint: ""          # a best.pt from `ropedreamer train`; empty: the shipped checkpoint
    horizon: 50             # forecast steps per plan
    warmup: 5               # observed steps filtered into the latent state
    max_step_m: 0.1
    link_tolerance: 0.1     # relative link-length error accepted in /rope/state
    threads: 1              # torch threads for inference
    frame_id: world
rope_recorder:
  ros__parameters:
    output_dir: ""          # bag directory to create; default rope_<date>_<time>
