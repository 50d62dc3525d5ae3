# Default parameters of the otm_sim node (ROS 2 parameter-file layout). Read at start-up when it
# exists in the working directory; --params-file files and -p overrides come after it.
# kappa and advection.* come from the scene (the `scene` parameter) unless set here or later.
# ROS 2 types YAML scalars: 1 is an integer, 1.0 a double; double parameters need the `.0`.
otm_sim:
  ros__parameters:
    rate_hz: 30.0                  # tick rate [Hz]
    real_time_factor: 1.0          # simulated seconds per wall second [1]
    # accuracy: balanced           # draft | balanced | precise; unset: the scene's preset
    frame_id: world                # header.frame_id of the point clouds
    publish:
      every_n_ticks: 1             # publish ~/material_points every N ticks
      nodes: false                 # also publish ~/nodes
      max_points: 0                # cap the cloud at N MPs (every k-th MP); 0: all
    diagnostic_updater:
      period: 1.0                  # /diagnostics period [s]
    recording:
      enabled: true                # record every topic to an MCAP bag
      directory: bags              # bags/<name>/
      compression: zstd            # none | lz4 | zstd
