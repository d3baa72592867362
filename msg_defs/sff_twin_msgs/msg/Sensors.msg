# What the simulated sensors of the rig report (parameters sensors.*), each reading
# quantize(value(t - delay_s) + bias + noise, resolution), sampled at its rate_hz and held.
std_msgs/Header header               # stamp: simulation time of the sample; frame_id: the link (hub) frame
float64 motor_angle                  # motor encoder: theta_m [rad]
float64 hub_angle                    # hub encoder: theta [rad]
float64 root_moment                  # root strain gauge: bending moment EI w''(0) [N m], > 0 when the tip bends towards +w
float64 tip_acceleration_tangential  # tip accelerometer, along the deformed link at the tip, outwards [m/s^2]
float64 tip_acceleration_normal      # tip accelerometer, normal to the link at the tip, towards +w [m/s^2]
