# Ground truth from the virtual rig (only written when recording the simulator).

uint64 host_time_ns   # simulation time mapped to host time, ns since the Unix epoch (= MCAP log_time)
bool contact          # the manipulator touches the probe
float64 location_mm   # true contact arc length s_c, mm from the base; NaN without contact
float64 force_n       # true force along the gauge axis, N, compression positive
