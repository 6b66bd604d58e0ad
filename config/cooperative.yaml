# Parameters of the cooperative nodelets (launch/cooperative_pipeline.launch loads this file at
# the root namespace: each top-level key is one nodelet's private namespace). Every key is
# required unless its comment says "optional": a nodelet started without a required key, or
# with a value of the wrong type or out of range, refuses to start, naming it; an optional key
# left out takes the default its comment gives. The launch file sets infra_vlm/model,
# infra_vlm/ratio, ego_vlm/model, ego_vlm/max_guidance_age and planner/model from its
# arguments. Units: m, s, m/s, rad as the names say; frames as in docs/architecture.md;
# the nodelets: docs/pipeline.md.

infra_vlm:
  model: ""                        # infrastructure model folder; "" = the shipped models/infra-tiny
  fixed_frame: world               # frame through which the ego grounding is looked up
  infrastructure_frame: infrastructure_lidar
  ratio: 5                         # >= 1: the model runs on sweep index % ratio == 0 (1 in 5: 2 Hz at 10 Hz sweeps)
  sweep_period: 0.1                # optional, default 0.1, >= 0: roadside sweep period (s); a sweep k periods after the
                                   # previous one advances the schedule by k (lost sweeps keep the 1-in-ratio numbering); 0 counts arrivals
  encoding: float16                # guidance payload: float32 | float16 | int8
  guidance_key_file: config/v2x_demo.key  # HMAC key (relative: to the package; the demo key is public)
  tf_timeout: 0.05                 # wait for the ego grounding transform (s); without it the sweep is skipped (counted)
  command_max_age: 1.0             # a command older than this at the vehicle stamp is not used (STRAIGHT) (s)
  generate_advice: true            # also generate the text advice (after the guidance is sent), when subscribed
  advice_every: 4                  # >= 1: advice on every 4th guidance (it runs on the model's worker after the guidance)
  advice_max_tokens: 0             # 0: the model config's advice_max_tokens
  threads: 1                       # >= 1: torch intra-op threads of this process (process-wide: the first model
                                   # nodelet loaded into a manager sets them, a different value later is a warning)
  queue_size: 2                    # >= 1: fused-queries subscriber and output queues (messages)

# EgoVlm does not plan a sweep whose ego speed is unknown (PerceptionQueries.sensor_velocity_known
# false: the first vehicle sweep of a stream): no planning latent, no trajectory for it; its
# diagnostics count it as "not planned: ego_state_unknown". It subscribes its queries only while
# its outputs have subscribers (the Planner likewise).
ego_vlm:
  model: ""                        # ego model folder; "" = the shipped models/ego-tiny
  fixed_frame: world               # frame of the vehicle_lidar pose (yaw rate)
  max_guidance_age: 0.5            # guidance older than this at the vehicle sweep stamp is stale (s)
  guidance_history: 8              # optional, default 8, >= 1: accepted guidance messages kept
  guidance_key_file: config/v2x_demo.key  # the infrastructure's key
  replay_window: 32                # optional, default 32, 1..64: sequence numbers accepted once each up to this far behind the newest
  replay_source_horizon: 1.0       # optional, default 1.0, >= 0: source stamps older than the newest accepted by more are refused (s)
  accept_producer_restart: true    # optional, default true: a restarted infrastructure (sequence from 1, newer stamps) is accepted
  tf_timeout: 0.02                 # >= 0: wait for the sweep's pose (s); without it the yaw rate is 0 (counted)
  command_max_age: 1.0             # >= 0: a command older than this at the sweep stamp is not used (STRAIGHT) (s)
  threads: 1                       # >= 1: process-wide, as infra_vlm's
  queue_size: 2                    # >= 1: queries subscriber and output queues (messages)

planner:
  model: ""                        # the same ego model folder as ego_vlm (its planner head); "" = models/ego-tiny
  min_score: 0.0                   # perceived agents below this score are not obstacles
  queue_size: 5                    # >= 1: subscriber and output queues; also sizes the latent/queries synchroniser (x4)
  safety:
    max_speed: 25.0                # m/s
    max_acceleration: 4.0          # m/s^2
    max_deceleration: 8.0          # m/s^2
    max_curvature: 0.25            # 1/m
    curvature_min_speed: 1.0       # m/s: slower segments are not checked for curvature
    ego_length: 4.084              # m
    ego_width: 1.85                # m
    margin: 0.3                    # m on every side of the ego footprint
    brake_deceleration: 4.0        # m/s^2 of the braking fallback
  # The speed-limiting layer between the head and the safety check (cooperative/speed_profile.h):
  # keeps the model's path, re-times it to keep a time gap to the lead object on it. Every key
  # optional, with the core's default; speed_limit/enabled false restores model-or-braking.
  speed_limit:
    enabled: true                  # optional, default true
    time_gap: 1.0                  # optional, default 1.0, >= 0: time gap kept to the lead at the ego's speed (s)
    standstill_gap: 2.0            # optional, default 2.0, >= 0: gap between the footprints at rest behind the lead (m)
    max_acceleration: 2.0          # optional, default 2.0, > 0: ramp from the measured speed (m/s^2; <= safety/max_acceleration)
    max_deceleration: 7.5          # optional, default 7.5, > 0: hardest braking it plans to keep the gap (m/s^2; < safety/max_deceleration)
    comfort_deceleration: 3.0      # optional, default 3.0, > 0: to stop for a later block (m/s^2)
    lead_deceleration: 6.0         # optional, default 6.0, > 0: the lead's own braking assumed (m/s^2)
    path_step: 0.25                # optional, default 0.25, > 0: path sampling (m)
