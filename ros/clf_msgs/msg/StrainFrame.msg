# One ODiSI measurement of one channel (OMSP "measurement" message), as received.
# Gauge k (0-based) sits at first_gauge_location_mm + k * gauge_pitch_mm along the fiber.

# Quality factor quantisation: quality[k] = round(clamp(q, 0, 1) * QUALITY_STEPS);
# QUALITY_UNAVAILABLE where OMSP sent no number. Decoded q = quality[k] / QUALITY_STEPS.
uint8 QUALITY_STEPS=250
uint8 QUALITY_UNAVAILABLE=255

uint64 host_time_ns              # host receive time, ns since the Unix epoch (= MCAP log_time)
uint32 sequence                  # OMSP "sequence number" (device counter, wraps at 2^32)
uint8 channel                    # OMSP channel, 1..8

# Device clock exactly as sent by the interrogator (not converted).
uint16 device_year
uint8 device_month
uint8 device_day
uint8 device_hour
uint8 device_minute
uint8 device_second
uint16 device_millisecond
string device_time_zone

float32 gauge_pitch_mm           # spacing of the gauges, mm
float32 first_gauge_location_mm  # location of gauge 0 along the fiber, mm
float32[] strain                 # microstrain, NaN where OMSP sent null
uint8[] quality                  # one per gauge (see quantisation above), or empty if not sent
