# The margin of one post-fault active-current ramp rate.

float64 ramp_rate               # post-fault active-current ramp [A/s]
bool stable_if_cleared_now
float64 boundary_distance       # signed distance of the post-clearing state to the TLRoA boundary, > 0 inside
float64 time_to_window_close    # [s] until the current stable window closes; NaN if not in one or open to the horizon
float64 time_to_next_window     # [s] until the next stable window opens; NaN if in one or none within the horizon
