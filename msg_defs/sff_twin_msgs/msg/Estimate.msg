# The shadow twin's estimate of the real arm's state (twin.mode: shadow), each value with its
# standard deviation, and the filter's health at the same instant.
std_msgs/Header header               # stamp: the estimate's time, in the measurements' time base; frame_id: the link (hub) frame
float64 motor_angle                  # theta_m [rad]
float64 motor_angle_std
float64 motor_speed                  # d theta_m/dt [rad/s]
float64 motor_speed_std
float64 hub_angle                    # theta [rad]
float64 hub_angle_std
float64 hub_speed                    # d theta/dt [rad/s]
float64 hub_speed_std
float64 spring_torque                # k (theta_m - theta) [N m]
float64 spring_torque_std
float64 tip_deflection               # w(L) [m], in the link frame
float64 tip_deflection_std
float64 tip_deflection_rate          # dw/dt at the tip [m/s]
float64 tip_deflection_rate_std
float64 tip_slope                    # dw/ds at the tip [rad]
float64 tip_slope_std
geometry_msgs/Point tip_position     # in the base frame [m]
geometry_msgs/Point tip_position_std # the standard deviation of each coordinate [m]
float64[] modal_coordinates          # the reduced model's coordinates z
float64[] modal_coordinates_std
float64 nis                          # normalized innovation squared of the last update
uint32 nis_degrees_of_freedom        # readings in that update
float64 window_nis                   # NIS summed over shadow.nis_window_s (shown, no longer the verdict)
float64 window_nis_bound             # its 99.9 % chi-square bound
uint8 agreement                      # 0: consistent; 1: suspect (the mismatch evidence at half of shadow.mismatch_evidence); 2: mismatch (the evidence reached shadow.mismatch_evidence; held while it lasts, at most shadow.mismatch_hold_s after)
