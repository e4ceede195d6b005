# Simulator node parameters (placeholders until the simulator node lands; see issue 6).
/**:
  ros__parameters:
    sim:
      step: 0.001               # s, integration step of the coupled model
      publish_rate: 100.0       # Hz, VibrationState publish rate
