# XM430 state read by the actuator driver.

uint64 host_time_ns        # host receive time, ns since the Unix epoch (= MCAP log_time)
uint16 realtime_tick       # XM430 Realtime Tick (ms, device counter, wraps at 32767)
int32 ticks                # Present Position, 4096 ticks per revolution
float64 position_mm        # tendon travel from home, mm, positive = pulling
float64 velocity_rpm       # Present Velocity, rev/min
float64 velocity_mm_s      # tendon speed, mm/s
float64 current_ma         # Present Current, mA
bool moving                # Moving register
uint8 moving_status        # Moving Status register (raw bits)
uint8 hardware_error       # Hardware Error Status register (raw bits), 0 = none
