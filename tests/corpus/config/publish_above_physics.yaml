# expect: err sim.publish_rate_hz
sim:
  physics_rate_hz: 100.0
  publish_rate_hz: 200.0
