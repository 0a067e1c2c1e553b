# State of the orchestrator, published at every change and periodically.
uint8 STATE_IDLE=0
uint8 STATE_ROTATING=1
uint8 STATE_SETTLING=2
uint8 STATE_MEASURING=3
uint8 STATE_SOLVING=4
uint8 STATE_DONE=5
uint8 STATE_FAILED=6
uint8 STATE_WAITING=7      # not ready: a required device stream has not been received yet
uint8 STATE_DISTURBED=8    # measuring: a disturbed span was cut out, the dwell is extended
std_msgs/Header header
uint8 state                # one of STATE_*
string state_name          # idle, rotating, settling, measuring, solving, done, failed, waiting,
                           # "disturbed, extending"
string scheme              # scheme of the fix in progress or last run ('' when none yet)
uint32 position_index      # 0-based index of the current position in the sequence
uint32 position_count      # number of positions in the sequence
float64 progress           # 0..1, fraction of the sequence's planned time elapsed
string last_failure        # reason of the last failed fix ('' when none)
