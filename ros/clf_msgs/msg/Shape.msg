# Planar shape of the robot's backbone in its base frame (x along the base's axis, y in the
# bending plane, mm), reconstructed from one strain frame by integrating the curvature the
# fiber reads (docs/physics.md, "Shape from strain"), with the estimated contact on it.

uint64 host_time_ns        # time the shape was made, ns since the Unix epoch (= MCAP log_time)
uint64 frame_host_time_ns  # host receive time of the strain frame it comes from
uint32 sequence            # OMSP sequence number of that frame
float32[] s_mm             # arc length from the base of each point, mm
float32[] x_mm             # backbone position of each point, mm
float32[] y_mm
float32[] curvature_per_m  # curvature at each point, 1/m, positive bending toward +y
float64 tip_x_mm           # tip position (s = length), mm
float64 tip_y_mm
float64 tip_angle_deg      # tangent angle at the tip, degrees
float64 contact_s_mm       # estimated contact point (arc length), mm; NaN without contact
float64 contact_x_mm
float64 contact_y_mm
float64 force_n            # estimated force at the contact point, N; NaN without contact
