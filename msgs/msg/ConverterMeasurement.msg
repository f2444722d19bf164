# One sample of a grid-following converter, as measured at its controller.
# SI units; voltages and currents are peak values in the PLL's dq frame.

builtin_interfaces/Time stamp   # sample time
string converter_id
float64 v_d                     # PCC voltage in the PLL frame, d axis [V, peak]
float64 v_q                     # PCC voltage, q axis [V, peak]
float64 i_d                     # converter current, d axis [A, peak]
float64 i_q                     # converter current, q axis [A, peak]
float64 pll_angle               # PLL angle [rad], wrapped or unwrapped
float64 pll_frequency           # PLL angular frequency [rad/s], absolute
