# sff_twin: default configuration (ROS 2 parameter file; `ros2 param load` accepts it).
#
# The default arm: a 1 m x 40 mm x 3 mm aluminium strip (E = 69 GPa, 2700 kg/m^3:
# EI = 69e9 * 0.04 * 0.003^3 / 12 = 6.21 N m^2, rho = 2700 * 0.04 * 0.003 = 0.324 kg/m)
# clamped to a small hub, driven through a torsional spring by a small geared motor
# (reflected rotor inertia 1.6e-2 kg m^2), carrying a 0.5 kg payload.
# Units are SI (REP-103). Embedded in the binary: this file is the default.
sff_twin:
  ros__parameters:
    link:
      length: 1.0              # L [m], > 0
      flexural_rigidity: 6.21  # EI [N m^2], > 0
      mass_per_length: 0.324   # rho [kg/m], > 0
      damping_ratio: 0.0       # modal damping ratio of every flexible mode [-], >= 0 (live)
    hub:
      radius: 0.05             # R [m], >= 0: the link root sits R from the axis
      inertia: 2.0e-3          # Jh [kg m^2], >= 0
    motor:
      inertia: 1.6e-2          # Jm [kg m^2], > 0
      friction: 0.0            # viscous friction bm [N m s/rad], >= 0 (live)
    joint:
      stiffness: 50.0          # k [N m/rad], > 0
      damping: 0.0             # c, parallel to k [N m s/rad], >= 0 (live)
    payload:
      mass: 0.5                # mp [kg], >= 0 (live: pick and place)
      inertia: 5.0e-4          # Jp about the tip [kg m^2], >= 0 (live)
    model:
      elements: 40             # FEM link elements, 1..400
      modes: 4                 # flexible modes kept by the reduced model, 1..20
      softening: false         # in-plane centrifugal softening in frequency answers
    servo:
      kp: 0.5                  # speed servo P gain [N m s/rad], >= 0 (live)
      ki: 2.0                  # speed servo I gain [N m/rad], >= 0 (live)
      torque_limit: 5.0        # speed servo saturation [N m], > 0 (live)
    sim:
      physics_rate_hz: 1000.0  # physics step rate [Hz], 100..20000
      publish_rate_hz: 200.0   # state publication rate [Hz], 1..1000, <= physics rate
      clock_mode: realtime     # realtime | fast
      real_time_factor: 1.0    # sim seconds per wall second, 0..1000 (0 in fast mode: unthrottled) (live)
      publish_clock: false     # publish /clock even at 1x real time
      cpu_affinity: -1         # CPU shared by the loop and the middleware's event loop, -1: not pinned
      max_rss_mb: 512.0        # resident memory [MiB] over which the twin exits (status 3), 0 disables
      middleware_stall_s: 5.0  # middleware silence to the twin's own probe [s] before ERROR, 0 disables
      middleware_stall_exit: false # exit (status 3) on a middleware stall, else report only
    command:
      timeout_s: 0.5           # deadman timeout [s], >= 0, 0 disables (live)
      torque_limit: 5.0        # torque commands saturate to +-this [N m], > 0 (live)
      reliability: reliable    # reliable | best_effort (command subscriptions)
    names:
      motor_joint: motor_joint # JointState name of the motor
      hub_joint: hub_joint     # JointState name of the hub
      base_frame: base_link    # frame id of the base (inertial) frame
      link_frame: link         # frame id of the link (hub) frame
    # ros2_control's topic hardware interface (joint_state_topic_hardware_interface/
    # JointStateTopicSystem): commands and states as sensor_msgs/JointState, names relative to
    # the namespace. examples/ros2_control/ has a matching <ros2_control> block.
    topic_hardware:
      enabled: false                       # subscribe to command_topic, publish state_topic
      command_topic: robot_joint_commands  # effort (torque) or velocity (speed servo) of names.motor_joint
      state_topic: robot_joint_states      # position, velocity, effort of the motor, hub and tip joints
      tip_joint: tip_joint                 # state-only joint: tip deflection [m], its rate [m/s], effort 0
    frequencies:
      republish_step: 0.1      # re-publish natural_frequencies after this hub-speed change [rad/s] (live)
    record:
      chunk_s: 1.0             # --record: write a chunk once it spans this long [s], 0.01..60 (a crash loses at most one chunk)
      sync_s: 1.0              # --record: sync the file to disk at least this often [s], 0.01..600
    # The simulated sensors (sensors topic, simulate --sensors): each reading is
    # quantize(value(t - delay_s) + bias + N(0, noise_std^2), resolution), sampled at rate_hz and
    # held between samples. noise_std, bias and resolution are live; rate_hz, delay_s and the
    # seed are fixed once the node runs. The defaults are those of a calibrated rig (bias 0, no
    # transport delay):
    # - encoders: 4096-line quadrature, read on every edge (x4): resolution 2 pi/16384 rad;
    #   noise_std resolution/sqrt(12) (one count's uniform spread, for the disk's graduation
    #   error; the quantization adds its own resolution^2/12 to the variance); 1 kHz.
    # - root strain gauge: a full bridge at the link root (as on Quanser's rotary flexible link)
    #   with a bridge amplifier of 1 microstrain RMS noise and a 16-bit ADC over +-1000
    #   microstrain. On the default strip the surface strain is M c/EI (c = 1.5 mm, half the
    #   thickness), so 1 microstrain is 1e-6 * 6.21/0.0015 = 4.14e-3 N m and one ADC step
    #   2000/65536 microstrain = 1.263e-4 N m; 1 kHz. Other arms: scale both by EI/c.
    # - tip accelerometer: a +-3 g analog MEMS part (ADXL335: 150 ug/sqrt(Hz) on x and y) behind a
    #   250 Hz anti-alias filter, read at 500 Hz by a 12-bit ADC over +-3 g: noise
    #   150e-6 * 9.80665 * sqrt(250) = 2.33e-2 m/s^2, resolution 6 * 9.80665/4096 = 1.437e-2 m/s^2.
    sensors:
      motor_angle:
        noise_std: 1.1070552760218615e-4  # [rad], >= 0 (live)
        bias: 0.0                         # [rad], finite (live)
        resolution: 3.834951969714103e-4  # quantization step [rad], >= 0, 0: none (live)
        rate_hz: 1000.0                   # sampling rate [Hz], > 0
        delay_s: 0.0                      # transport delay [s], 0..1
      hub_angle:
        noise_std: 1.1070552760218615e-4  # [rad], >= 0 (live)
        bias: 0.0                         # [rad], finite (live)
        resolution: 3.834951969714103e-4  # [rad], >= 0 (live)
        rate_hz: 1000.0                   # [Hz], > 0
        delay_s: 0.0                      # [s], 0..1
      root_moment:
        noise_std: 4.14e-3                # [N m], >= 0 (live)
        bias: 0.0                         # [N m], finite (live)
        resolution: 1.263427734375e-4     # [N m], >= 0 (live)
        rate_hz: 1000.0                   # [Hz], > 0
        delay_s: 0.0                      # [s], 0..1
      tip_acceleration:
        noise_std: 2.33e-2                # each axis [m/s^2], >= 0 (live)
        bias: 0.0                         # [m/s^2], finite (live)
        resolution: 1.43652099609375e-2   # [m/s^2], >= 0 (live)
        rate_hz: 500.0                    # [Hz], > 0
        delay_s: 0.0                      # [s], 0..1
      seed: 0                             # noise seed, integer >= 0: the same seed, the same noise
    # What the twin is: simulate (the arm itself) or shadow (beside a real arm: a state estimator
    # on the reduced model, fed by measured/joint_states, measured/sensors and the commanded
    # torque; the sensors.* noise above is then the real sensors' noise it assumes).
    twin:
      mode: simulate                      # simulate | shadow
    shadow:
      sensors: motor_angle,hub_angle      # sensors used: motor_angle, hub_angle, root_moment, tip_acceleration
      nis_window_s: 0.25                  # NIS summed over this much filter time (shown) [s], 0.01..10
      mismatch_variance_ratio: 8.0        # the test detects innovations this many times too large [-], 1.5..1000
      mismatch_evidence: 60.0             # evidence for a mismatch (ERROR), WARN from half [nats], 1..10000
      mismatch_hold_s: 5.0                # a mismatch outlasts its evidence at most this long [s], 0..600
      measurement_timeout_s: 0.1          # no measurement this long: missing (WARN) [s], 0.001..60
    # The estimator's tuning (shadow mode and sff_twin estimate): white-noise densities of the
    # process noise and the initial uncertainty of a filter started with the arm at rest.
    estimator:
      torque_noise: 0.001                 # torque error [N m/sqrt(Hz)], >= 0
      rigid_acceleration_noise: 0.01      # on both angles [rad/s^2/sqrt(Hz)], >= 0
      modal_acceleration_noise: 0.01      # on every mode, as tip acceleration [m/s^2/sqrt(Hz)], >= 0
      initial_angle_std: 0.01             # [rad], >= 0
      initial_speed_std: 0.1              # [rad/s], >= 0
      initial_tip_deflection_std: 0.05    # first mode's tip deflection [m], >= 0
      history_s: 0.1                      # late measurements used back to this far [s], 0.001..10
