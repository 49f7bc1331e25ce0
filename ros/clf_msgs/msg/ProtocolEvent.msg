# A change in the experiment protocol: a test starts or ends, a phase begins, a stop and its reason.

uint8 KIND_TEST_START=0   # a repetition of a test begins (test_id, repetition set)
uint8 KIND_PHASE=1        # a phase begins (phase names it: settling, approach, stopping, returning, ...), or a note within one
uint8 KIND_STOP=2         # the motion was stopped (reason says why)
uint8 KIND_TEST_END=3     # the repetition ended normally
uint8 KIND_ABORT=4        # the repetition was abandoned (reason says why)

uint64 host_time_ns       # host time of the event, ns since the Unix epoch (= MCAP log_time)
uint8 kind
string event              # the protocol's own name for it: phase, stop-force, peak, finished, an interlock
string test_id            # cv1..cv8, cc1..cc8; empty outside a test
uint8 repetition          # 1..3; 0 outside a test
string phase
string reason
