# Joint position setpoints sent to the robot for the end of the next control period.
# Fixed size so that every payload of the topic has one layout.
builtin_interfaces/Time stamp
float64[6] position   # rad
float64[6] velocity   # rad/s, the servo's feed-forward
