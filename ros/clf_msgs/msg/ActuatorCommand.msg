# A command sent to the XM430, and why it was sent.

uint8 KIND_GOAL_POSITION=0   # move to goal_position_mm (goal_ticks) with the profile velocity
uint8 KIND_STOP=1            # hold the present position
uint8 KIND_TORQUE_OFF=2
uint8 KIND_TORQUE_ON=3

uint64 host_time_ns          # host send time, ns since the Unix epoch (= MCAP log_time)
uint8 kind
float64 goal_position_mm     # tendon travel from home, mm (NaN when kind has no goal)
int32 goal_ticks             # the same goal in motor ticks
float64 profile_velocity_mm_s
string reason                # e.g. "approach cv3 rep 1", "force limit 0.10 N reached"
