# One motion-capture frame.

uint64 host_time_ns   # host receive time, ns since the Unix epoch (= MCAP log_time)
uint64 frame          # frame number of the motion-capture system
Marker[] markers
