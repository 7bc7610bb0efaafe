# The default study: every family on planar3r, titan2 and wam7 (docs/pipeline.md: the default params.yaml).

families: [mlp, rbf, grnn, anfis, fuzzy_ga]

urdf_robots: {}   # robots declared by their URDF (docs/robots.md: your own arm in the study)

sample:   # the study's robots and their working regions (docs/pipeline.md: the default params.yaml)
  planar3r:
    n: 10002
    seed: 0
    damping: 0.01
    sampler: uniform
    split: "0.7,0.15,0.15"
    region: {method: rejection, joints_deg: [null, [0, 130], [0, 130]], radius: 0.8}
  titan2:
    n: 20000
    seed: 0
    damping: 0.01
    sampler: uniform
    split: "0.7,0.15,0.15"
    region:
      reference_deg: [0, 60, -110, 30, 0, 0]
      radius: 10.0
      cone_deg: 20.0
      master_workspace: {robot: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
                         motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0]}
      margin: 2.0
      margin_deg: 5.0
  wam7:
    n: 20000
    seed: 0
    damping: 0.01
    sampler: uniform
    split: "0.7,0.15,0.15"
    region:
      radius: 0.254
      cone_deg: 20.0
      master_workspace: {robot: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
                         motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0]}
      margin: 0.0508
      margin_deg: 5.0

train:
  mlp:          # LM (trainlm), one 2x32 network per J† column (docs/pipeline.md: the default params.yaml)
    trainer: lm
    loss: mse        # the thesis' trainlm; dls_cost weighs errors by the DLS cost (docs/families.md)
    hidden: [32, 32]
    features: sincos
    group_columns: each
    base_rotation: true
    epochs: 60
    max_fail: 25
    seed: 0
  rbf:          # newrbe with the spread chosen on the validation split (docs/families.md)
    design: exact
    base_rotation: true
    regularization: 1.0e-4
    spread_search: true
    spread_metric: median_abs
    spread_unit: spacing      # spreads in units of the inputs' median nearest-neighbour distance
    spread_grid: [1.5, 2, 3, 4, 5, 7]
    seed: 0
  grnn:         # newgrnn with the spread chosen on the validation split
    base_rotation: true
    spread_search: true
    spread_metric: median_abs
    spread_unit: spacing
    spread_grid: [0.5, 0.7, 1, 1.4, 2, 3]
    seed: 0
  anfis:        # 45 fuzzy c-means rules (genfis3) on q2..qn, chosen on validation (docs/families.md)
    partition: cluster
    n_rules: 45
    base_rotation: true
    epochs: 10
    step_size: 1.6
    ridge: 1.0e-6
    seed: 0
  fuzzy_ga:     # GA designs the partition, least squares the rule outputs (docs/families.md)
    consequents: least_squares
    base_rotation: true
    mf_bits: auto             # from the input count: 2 inputs 3…33 MFs, 4 inputs 3…9, 5 inputs 3 or 5
    shared_partition: true    # one input partition for all of a group's J† elements
    smoothing: 1.0e-3
    population: 16
    parents: 8
    generations: 16
    seed: 0

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  dls_null_space_gain: 0.0   # 0: the minimum-norm DLS (docs/evaluation.md: the DLS of a redundant arm)
  timing_repeats: 5
  timing_steps: 200      # per repeat, spread along the path: medians of 5 × 200 calls
  trajectories:   # the named test paths per robot (docs/pipeline.md: the default params.yaml)
    planar3r:
      circle: {radius: 0.3, center_angle_deg: 0.0, yaw_deg: 0.0, tilt_deg: 0.0, duration: 10.0, dt: 0.01}
      rectangle: {width: 0.4, height: 0.3, yaw_deg: 0.0, tilt_deg: 0.0, duration: 10.0, dt: 0.01}
    titan2:
      path3d: {amplitude: [6.0, 4.0, 5.0], duration: 20.0, dt: 0.005}
      circle: {radius: 5.0, center_angle_deg: 90.0, yaw_deg: 0.0, tilt_deg: 0.0, duration: 10.0, dt: 0.005}
      rectangle: {width: 8.0, height: 6.0, yaw_deg: 90.0, tilt_deg: 30.0, duration: 10.0, dt: 0.005}
      teleop: {master: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
               harmonics: [1, 2, 1, 2, 1, 2, 1], motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0],
               duration: 20.0, dt: 0.005}
    wam7:
      path3d: {amplitude: [0.1524, 0.1016, 0.127], duration: 20.0, dt: 0.005}
      circle: {radius: 0.127, center_angle_deg: 90.0, yaw_deg: 0.0, tilt_deg: 0.0, duration: 10.0, dt: 0.005}
      teleop: {master: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
               harmonics: [1, 2, 1, 2, 1, 2, 1], motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0],
               duration: 20.0, dt: 0.005}
  suite:   # random smooth closed paths in the working region (docs/pipeline.md: the default params.yaml)
    count: 24
    seed: 0
    duration: 10.0
    by_robot:
      planar3r: {dt: 0.01, amplitude: 0.3, speed: 0.3}
      titan2: {dt: 0.005, amplitude: 6.0, speed: 6.0}
      wam7: {dt: 0.005, amplitude: 0.15, speed: 0.15}   # the Titan's, in metres

export:   # formats per family; ONNX in float64 (docs/export.md)
  mlp: {formats: "text,c,onnx", onnx_dtype: float64}
  rbf: {formats: "text,c"}
  grnn: {formats: "text,c"}
  anfis: {formats: "text,c"}
  fuzzy_ga: {formats: "text,c"}

sim:   # `ikpipe sim`: the exported C module in a MuJoCo physics loop (docs/simulation.md)
  control_rate_hz: 1000
  timestep_s: 0.0002
  servo: pd                 # PD with gravity compensation; computed_torque: the ideal servo
  bandwidth_hz: 20
  damping_ratio: 1.0
  torque_limit_nm: null
  delay_steps: 0
  mode: open
  closed_loop_gain: 10.0
  gravity: true
  inertia: urdf             # a URDF's own inertias; robot files get the default link below
  link_mass_kg: 1.0
  link_radius_m: 0.05
  paths: [path3d, teleop]
  families: [mlp, rbf]      # the study's sim stages: these families on every robot
  by_robot:
    planar3r: {paths: [circle, rectangle]}
