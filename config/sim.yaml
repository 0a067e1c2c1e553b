# Simulated devices for `./nfs bringup --sim` and `./nfs demo` (CONTRACT.md §7).
# The truth the north finder should recover, and the grades of the simulated sensors.
# Read by nfs_ros.sim.world.SimParams.from_yaml; every key is optional (defaults shown).
/**:
  ros__parameters:
    sim:
      azimuth_deg: 30.0         # γ0: azimuth of the gyro's sensitive axis at θ = 0, clockwise from true north
      latitude_deg: 45.0        # true latitude of the site, degrees, north positive
      seed: 1                   # random seed of every simulated noise stream (runs are reproducible)
      base_roll_deg: 0.0        # tilt of the rigid base under the turntable: roll about x at θ = 0
      base_pitch_deg: 0.0       # ... and pitch about y at θ = 0 (the axis elevation varies with θ)
      gyro:
        grade: dsp1760          # dsp1760 | navigation | tactical | ideal: the defaults of the four below
        # Explicit values override the grade (.nan = take the grade's value):
        arw_deg_per_sqrt_h: .nan            # angle random walk, °/√h (dsp1760: 0.012)
        bias_deg_per_h: .nan                # constant bias, °/h (dsp1760: 0.5)
        bias_instability_deg_per_h: .nan    # flicker floor, °/h (dsp1760: 0.05)
        scale_factor_error_ppm: .nan        # scale-factor error, ppm (dsp1760: 50)
      inclinometer:
        noise_deg: 0.002        # white noise per reading, degrees
        bias_roll_deg: 0.0      # constant roll error, degrees
        bias_pitch_deg: 0.0     # constant pitch error, degrees
      turntable:
        max_rate_deg_per_s: 90.0          # slew rate (a small motorised rotary stage)
        acceleration_deg_per_s2: 180.0    # trapezoidal profile
        index_sigma_deg: 0.005            # 1σ error of the true stop against the encoder, per move
        encoder_resolution_deg: 0.0002    # encoder quantum
        settle_time: 0.2                  # s the controller stays BUSY after arriving
        min_angle_deg: -360.0             # the controller refuses targets outside these
        max_angle_deg: 360.0
        ringing_amplitude_deg: 0.0003     # the platform rocks about its x axis after each stop ...
        ringing_frequency_hz: 8.0         # ... at this frequency ...
        ringing_decay: 0.2                # ... decaying with this time constant, s (gyro and inclinometer see it)
