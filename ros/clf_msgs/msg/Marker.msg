# One motion-capture marker.

string name              # base_1..3, cm_1..9, mount_1..3
float64[3] position_mm   # x, y, z in the motion-capture world frame, mm
bool occluded            # true when the system had no position this frame (position is NaN)
