# One DFG55 force reading.

uint64 host_time_ns   # host receive time, ns since the Unix epoch (= MCAP log_time)
float64 force_n       # N, sign convention applied: positive = the manipulator pushes the probe
string unit           # unit the gauge replied in (e.g. "N", "lbF")
string raw            # the reply line as received, without the line ending
