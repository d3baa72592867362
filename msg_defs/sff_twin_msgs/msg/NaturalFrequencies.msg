std_msgs/Header header
float64 hub_speed              # [rad/s] the frequencies belong to
uint8 boundary                 # as in GetNaturalFrequencies
bool softening                 # in-plane centrifugal softening included
bool stable
float64[] frequencies_hz       # flexible modes, ascending; the rigid-body mode is not listed
