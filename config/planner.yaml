# Planner node parameters (placeholders until the planner node lands; see issue 6).
/**:
  ros__parameters:
    planner:
      model_file: ""            # trained BPNN model (models/...); "" = none (bpnn falls back to qc)
      default_method: bpnn      # qc | pso | bpnn, used when a request's method is empty
      pso:
        particles: 99
        iterations: 80
