# The boundary of the time-limited region of attraction of one ramp rate in
# the (delta, omega) plane.

string converter_id
float64 ramp_rate               # [A/s]
float64 settle_time             # [s]
float64 level                   # Lyapunov level c of the initial set
float64[] delta                 # [rad], closed polygon, first vertex not repeated
float64[] omega                 # [rad/s]
