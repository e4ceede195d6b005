# Planner node parameters (declared from the table in flexarm_planner/ros/params.py, with
# descriptions and ranges; README "ROS nodes and commands"; test/ros/test_ros_params.py checks
# this file against it). arm_file and joint_names are not here: see the table.
# Node `planner` in namespace /flexarm; all are read-only, set at start.
/**:
  ros__parameters:
    model_file: ""            # trained BPNN model (.npz); "" = shipped models/default.npz
                              # (bpnn disabled with a warning while it does not exist); "none" = no model
    payload_model_file: ""    # BPNN model of the bpnn requests carrying a payload (payload > 0; payload 0
                              # keeps model_file); "" = shipped models/general_families_payload.npz
                              # beside the shipped model (none, with a warning, while it does not
                              # exist or is for another arm; none beside a model_file of your own);
                              # "none" = no payload model (model_file plans every request)
    default_method: bpnn      # qc | pso | bpnn, used when a request's method is empty
    bpnn_exemplars: 2         # nearest database exemplars a bpnn plan also scores (0 = network alone)
    bpnn_refine: 5            # Gauss-Newton steps on the paper model refining a bpnn plan online (0 = none)
    bpnn_refine_model: linearized  # linearized: then bpnn_blended_steps on paper + the linearised coupled model and the coupled check | paper: the paper steps alone (faster, rings more; plan times: docs/planning.md)
    bpnn_blended_steps: 2     # linearized: blended Gauss-Newton steps after the paper ones (0 = none)
    bpnn_linear_step: 0.03    # s, longest exact step of the linearised coupled model in them
    bpnn_coupled_guard: true  # paper refinement only: a plan predicted to ring more than its quintic on the coupled arm is refined on the coupled model instead
    bpnn_coupled_check: true  # linearized refinement only: a plan that rings more than its quintic on the coupled model (RK4 at 2 ms, 1 ms above 0.4 x the quintic's J) is replaced by an earlier step or the quintic
    bpnn_rescue: true         # a plan the network path left poor (the quintic, a stalled refinement, coupled far above paper) is searched again by a short PSO seeded with it (0.2-1 s; outcome SEARCHED)
    pso:
      particles: 99
      iterations: 80
      inertia: 0.7298
      cognitive: 1.49618
      social: 1.49618
      polish_iterations: 100
    robustness:               # the band a plan tolerates when its request names none (docs/uncertainty.md)
      stiffness_uncertainty: 0.0  # relative (0.2: every spring in 0.8-1.2 x nominal); 0 = none
      payload_lower: 0.0      # kg, the payload interval (both 0 = none)
      payload_upper: 0.0
    default_allowed_planning_time: 30.0  # s, for requests with allowed_planning_time 0; a search
                              # stops at it and answers its best so far (deadline_reached)
    calm:                     # the fastest calm move (requests with duration 0; docs/planning.md)
      residual_tolerance: 0.2 # m, residual end-effector amplitude after the stop allowed for a
                              # request whose residual_tolerance is 0
      residual_model: both    # paper | both (the larger of the paper and coupled models')
      window: 3.0             # s after the stop over which the residual amplitude is taken
      growth: 1.1             # ratio of consecutive durations of the scan
      resolution: 0.01        # s, the bisection's final bracket
      max_duration: 10.0      # s, the longest duration tried
    max_concurrent_pso: 2     # more simultaneous PSO requests are refused as "busy"
    service_depth: 1000       # KEEP_LAST depth of the service (ROS default 10 loses responses
                              # under concurrency: docs/robustness.md)
    executor_threads: 6
    warm_up: true             # plan once per method at start-up (false: the first request of each method loads the kernels)
    request_log: notable      # notable: routine qc/bpnn answers at DEBUG, the rest at INFO; all: every answer at INFO
    log_summary_period: 10.0  # s, one INFO line summing up the answers since the last (0 = none)
    execute_timeout: 5.0      # s, an execute request waits this long for the simulator action to accept
