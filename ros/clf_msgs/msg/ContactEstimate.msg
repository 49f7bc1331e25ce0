# Output of the contact cascade for one strain frame.

uint64 host_time_ns         # host time the estimate was made, ns since the Unix epoch (= MCAP log_time)
uint64 frame_host_time_ns   # host receive time of the strain frame it was computed from
float64 contact_probability # classifier output, 0..1
bool contact                # probability passed the bundle's threshold
float64 location_mm         # arc length of the argmax region, mm from the base; NaN without contact
float64 refined_location_mm # parabolic peak refinement; NaN without contact
float64 force_n             # max of the force distribution, N; NaN without contact
float32[] force_distribution # one value per region (64 over 170 mm by default); empty without contact
