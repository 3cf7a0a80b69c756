# A 0.5 x 0.4 m rectangular base that can reverse (docs/results.md, "A rectangular
# base"): `ssmg eval --config docs/bench/rectangle.yaml` runs any set with it.
navigator:
  memory:
    occupancy:
      footprint: [[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]
  # One control period (0.25 s in the simulator) at 1 m/s backs up one step's length.
  backup_speed_mps: 1.0
