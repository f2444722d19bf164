# The monitor's assessment of one measurement.

builtin_interfaces/Time stamp   # stamp of the measurement assessed
string converter_id
uint8 PHASE_NORMAL=0
uint8 PHASE_FAULT=1
uint8 PHASE_RECOVERY=2
uint8 PHASE_LOST_SYNC=3         # the PLL slipped a pole: loss of synchronism
uint8 phase
uint8 DATA_OK=0                 # fresh data the monitor trusts
uint8 DATA_UNTRUSTED=1          # data arrives but is not trusted yet (start-up, a gap, bad input, a clock step): never stable
uint8 DATA_STALE=2              # no usable data for the staleness timeout: phase as last known, never stable
uint8 DATA_NOT_KNOWN=3          # the monitor cannot assess this converter (no table for it): never stable
uint8 data_status
float64 fault_elapsed           # [s] since fault inception, 0 when NORMAL
float64 delta                   # estimated PLL angle relative to the grid [rad], in (-pi, pi]
float64 omega                   # estimated PLL frequency deviation [rad/s]
float64 recommended_ramp_rate   # fastest ramp [A/s] stable if cleared now; NaN if none
RampMargin[] ramps
