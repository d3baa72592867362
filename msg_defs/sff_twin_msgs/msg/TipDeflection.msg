std_msgs/Header header         # stamp: simulation time; frame_id: the link (hub) frame
float64 deflection             # w(L) [m], transverse, in the tangential frame
float64 deflection_rate        # dw/dt at the tip [m/s]
float64 slope                  # dw/ds at the tip [rad]
geometry_msgs/Point position   # tip position in the base frame [m]
float64[] modal_coordinates    # the reduced model's coordinates
