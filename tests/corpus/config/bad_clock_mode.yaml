# expect: err sim.clock_mode
sim:
  clock_mode: warp
