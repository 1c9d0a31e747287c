# Parameters of the ocean_current node. Use with:
#   ros2 run ocean_current current_node --ros-args --params-file config/ocean_current.yaml
# (or `current_node --ros-args --params-file ...` from the project's .venv).
ocean_current:
  ros__parameters:
    # SQLite current database made by `ocean-current ingest`; empty: the embedded default
    # (a SYNTHETIC CORA-shaped dataset, generated on first use).
    database: ""
    # Snapshot: ISO 8601, YYYY-MM-DD or YYYY-MM (the one snapshot of that month); empty: the
    # first. With time_interpolation: linear, any instant between the first and last snapshot.
    time: "2020-01"
    # nearest | trilinear | newton | spline | pchip  (spline is the paper's best)
    method: spline
    # none | linear (blend the two snapshots around `time`)
    time_interpolation: none
    # With time_interpolation linear: each pose's current at `time` + (its stamp - the first
    # pose's stamp), so that a month-long run moves smoothly through the months.
    follow_stamp: false
    # The deployment point: pose positions are offsets in metres from it.
    origin_latitude: 29.0     # degrees north (in the Kuroshio-like jet of the default data)
    origin_longitude: 117.5   # degrees east
    # spherical: the paper's Equation 3 (R = 6 371 393 m); wgs84: local tangent plane.
    geodesy: spherical
    # enu: x east, y north, z up (depth = -z), REP-103; ned: x north, y east, z down.
    frame_convention: enu
    frame_id: world
    # Topics (fixed at start; remapping with -r works too). UUV Simulator / DAVE consumers
    # listen on /hydrodynamics/current_velocity.
    pose_topic: pose
    current_topic: current_velocity
