# The predicted clearing windows of one ramp-rate setting (one message per
# ramp rate): clearing at a time t in [window_start[k], window_end[k]] leads
# back to synchronism.

builtin_interfaces/Time stamp
string converter_id
builtin_interfaces/Time fault_inception
float64 horizon                 # [s] since inception covered by the prediction
float64 ramp_rate               # [A/s]
float64[] window_start          # [s] since fault inception
float64[] window_end            # [s] since fault inception
