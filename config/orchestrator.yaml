# The orchestrator's parameters (docs/contract.md section 4), with their defaults and ranges.
# The same file serves the node (./nfs bringup --params FILE, or the launch file's
# orchestrator_params_file) and `./nfs replay BAG --params FILE`. Uncertainties are 1 sigma.
# Keyed /**/orchestrator: rcl applies it to the node in any namespace (a bare
# 'orchestrator:' would apply to /orchestrator only).
# Written by tools/write_orchestrator_yaml.py from nfs_ros/core/config.py.
/**/orchestrator:
  ros__parameters:
    # latitude in deg (NaN: from the NavSatFix topic) (range -90 to 90)
    latitude_deg: .nan
    # sensor_msgs/NavSatFix topic giving the latitude when latitude_deg is NaN (read-only)
    navsat_topic: /fix
    # 1-sigma error of the latitude used, deg (range 0 to 10)
    latitude_sigma_deg: 0.01
    # vehicle axis azimuth minus sensitive-axis azimuth at theta=0, deg (range -360 to 360)
    boresight_offset_deg: 0.0
    # default scheme: two_position, symmetric_two_position, four_position, multi_position, adaptive
    scheme: four_position
    # measuring time per main position, s (range 0.5 to 3600)
    dwell_time: 30.0
    # wait after a move before samples count, s (the upper bound with settle_from_data) (range 0 to 600)
    settle_time: 2.0
    # samples count once the gyro shows the platform settled (a test on the data)
    settle_from_data: true
    # settle test: its 0.4 s windows are cut in blocks this long, s (0.05: the test of bags recorded before this parameter) (range 0.02 to 0.1)
    settle_block_time: 0.025
    # settle test: a window passes when its block means scatter by less than this many times white noise's variance (2.0: the test of bags recorded before this parameter) (range 1.2 to 10)
    settle_variance_ratio: 3.0
    # a dwell settled by the data estimates its noise from the samples after the settle test's 0.4 s window (its mean: from all; false: the noise from all, as before)
    noise_after_settle_window: true
    # two-position schemes: add a short 90 deg position
    resolve_quadrant: true
    # stationary segments with a shorter dwell are ignored, s (range 0 to 600)
    min_dwell: 0.5
    # turntable angle change that ends a stationary segment, deg (range 0 to 1)
    stationary_tolerance_deg: 0.001
    # timeout of one turntable move, s (range 0.1 to 3600)
    rotate_timeout: 60.0
    # longest a fix may take, s (a longer plan is refused, a longer run aborted) (range 10 to 86400)
    max_fix_time: 3600.0
    # accuracy on demand: measure (adaptive re-planning) until the predicted 1-sigma heading error reaches this, deg (0: off, the scheme's plan; a request's own value wins) (range 0 to 10)
    target_sigma_deg: 0.0
    # budget of an on-demand fix, moves included, s: when spent, solve with the data so far (0: max_fix_time; a request's own value wins) (range 0 to 86400)
    max_time: 0.0
    # a request before every required stream was seen waits this long for them, s (range 0 to 600)
    startup_wait: 20.0
    # a stream silent this long fails the fix, s (range 0.01 to 60)
    stream_timeout: 2.0
    # observe instead of drive: a fix from whatever dwells the streams show (bag playback)
    passive: false
    # passive: the observation ends once the streams are silent this long, s (range 0.1 to 600)
    passive_idle_time: 2.0
    # passive: fail when no data arrives within this long of the request, s (range 0.1 to 3600)
    passive_start_timeout: 30.0
    # frame_id of the published fix (vehicle frame) (read-only)
    frame_id: base_link
    # frame_id of heading/pose: world-fixed, ENU-aligned (x east, y north, z up; REP-105 map) (read-only)
    world_frame_id: map
    # record every fix as a rosbag2 MCAP bag
    record: true
    # directory of the recorded bags
    bag_dir: bags
    gyro:
      # gyro angle random walk, deg/sqrt(h) (range 0 to 10)
      arw_deg_per_sqrt_h: 0.012
      # gyro bias instability, deg/h (range 0 to 100)
      bias_instability_deg_per_h: 0.05
      # gyro rate random walk, deg/h/sqrt(h) (range 0 to 100)
      rate_random_walk_deg_per_h_per_sqrt_h: 0.0
      # 1-sigma linear bias drift over a fix (e.g. thermal), deg/h per hour (range 0 to 100)
      drift_rate_sigma_deg_per_h_per_h: 0.0
      # 1-sigma constant (turn-on) gyro bias, deg/h: every fix solves it; the adaptive scheme takes it as zero to place its pair after two coarse stops where 2 sigma of it moves the pair by < 15 deg, else it makes three (range 0 to 1000)
      bias_sigma_deg_per_h: 0.5
      # when the data's gyro noise replaces the ARW: chi2, the dwells' own estimates pooled, where white noise at the ARW would exceed them 0.135 % of the time (3 sigma, the pool's distribution from its weights and degrees of freedom); normal: the test of bags recorded before this parameter (the estimates floored at the ARW, above 1 + 3 sqrt(2/nu)), which white noise exceeds about 4x as often
      noise_test: chi2
      # 1-sigma scale-factor error, ppm (range 0 to 100000)
      scale_factor_error_ppm: 100.0
      # expected gyro sample rate (0: not checked); below 90 % fails the fix (range 0 to 100000)
      expected_rate_hz: 0.0
    tilt:
      # 1-sigma error of the mean roll and pitch per position, deg (range 0 to 5)
      sigma_deg: 0.005
      # 1-sigma inclinometer bias per axis, deg (prior; estimated with the tilt) (range 0 to 10)
      bias_sigma_deg: 0.05
      # 1-sigma inclinometer scale-factor error, ppm (range 0 to 100000)
      scale_factor_error_ppm: 2000.0
      # 1-sigma inclinometer axes vs gyro axis, about the turntable axis, deg (range 0 to 10)
      misalignment_deg: 0.1
      # refuse a fix without inclinometer data
      required: true
      # largest platform roll/pitch accepted, deg (range 0 to 45)
      limit_deg: 3.0
    turntable:
      # 1-sigma error of the turntable angle per position, deg (range 0 to 5)
      index_sigma_deg: 0.005
      # 1-sigma error of the encoder zero vs the vehicle axis (boresight), deg (range 0 to 10)
      zero_sigma_deg: 0.0
    multi_position:
      # positions of multi_position (range 3 to 72)
      count: 6
    disturbance:
      # length of the chunks whose means are compared within a dwell, s (a disturbed chunk and one either side are cut out) (range 0.05 to 60)
      chunk_time: 1.0
      # a chunk mean this many sigma from the median of the dwell's chunks is disturbed (range 2 to 1000)
      threshold_sigma: 6.0
      # a tilt change within a dwell beyond this is disturbed, deg (0: not watched) (range 0 to 10)
      tilt_change_deg: 0.02
      # disturbed spans cut out of one dwell, each extending it to its planned time; one more fails the fix (range 0 to 100)
      retries: 3
