# One north-finding fix. Units SI (REP-103). See CONTRACT.md section 3.
std_msgs/Header header     # stamp: end of the last dwell; frame_id: vehicle frame (parameter)
float64 azimuth            # rad, [0, 2*pi), clockwise from true north, vehicle reference axis
float64 variance           # rad^2, total, > 0, from the error model
float64 yaw_enu            # rad, (-pi, pi], REP-103
float64 latitude           # rad, the value used
string scheme              # two_position, symmetric_two_position, four_position, multi_position, adaptive, ...
bool ambiguous             # true when the data cannot tell azimuth from its mirror image
float64 azimuth_alternative  # rad, the mirror solution when ambiguous, else NaN
# variance contributions (rad^2), one per error source of the seed paper, summing to variance
float64 variance_noise
float64 variance_drift
float64 variance_scale_factor
float64 variance_tilt
float64 variance_indexing
float64 variance_latitude
float64 gyro_bias          # rad/s, estimated
float64 duration           # s, from the first move to the fix
# extra fields (beyond the contract's minimum)
float64[] positions        # rad, turntable angles of the dwells used, in the order measured
float64[] dwell_times      # s, measuring time of each dwell (same order as positions)
float64 measuring_time     # s, total dwell time used by the solver (moves and settling excluded)
bool reliable              # false when the error model's first-order assumptions fail (see warning)
string warning             # why the fix is flagged (empty when none)
