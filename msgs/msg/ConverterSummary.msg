# One converter's line of a FarmSummary: its latest margin, condensed.

string converter_id
uint8 phase                     # StabilityMargin.PHASE_*
uint8 data_status               # StabilityMargin.DATA_*: anything but DATA_OK is never stable
float64 min_boundary_distance   # smallest boundary distance over the ramp rates [rad]; NaN if not known
bool[] stable_if_cleared_now    # per ramp rate, in ramp_rates' order
float64[] ramp_rates            # [A/s]
float64 recommended_ramp_rate   # fastest ramp [A/s] stable if cleared now; NaN if none
float64 time_to_next_change     # [s] until the nearest window closes or opens; NaN if none known
