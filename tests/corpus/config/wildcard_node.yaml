# expect: ok
/**:
  ros__parameters:
    sim:
      clock_mode: fast
