# ikpipe study parameters (default preset: every family on planar3r, titan2 and wam7 in
# ~30 minutes on a 2-core machine). Presets: params/thesis.yaml (the thesis' sizes),
# params/smoke.yaml (tiny, for CI), run as DVC experiments over this file without copying them:
#   ikpipe preset params/thesis.yaml | xargs -d '\n' dvc exp run --temp
# Degrees in robot files and here, radians in the code.

families: [mlp, rbf, grnn, anfis, fuzzy_ga]

# Robots declared by their URDF: each key becomes the robot file ikpipe/robots/<key>.yaml
# (dvc.yaml's robot stage, `ikpipe robot`) for the study robot of the same key in `sample`
# (add it there, and its eval trajectories). Every field is required; URDF lengths are metres:
#   urdf_robots:
#     myarm: {urdf: robots/myarm.urdf, base: base_link, tip: tool0, task: "x,y,z", length_unit: m}
urdf_robots: {}

# The study's robots are the keys of `sample`: one entry per robot, which every dvc.yaml stage
# iterates over (add a robot here and it is sampled, trained, evaluated and exported). `region`
# is the working region the dataset is drawn from and the models are trusted in
# (ikpipe/region.py; degrees, the robot's length unit), defined from the task, not from any
# evaluation path. A region is reached from its reference (method: task) unless it says
# method: rejection, as planar3r's does: its joint box picks the branch (docs/robots.md: Working regions).
sample:
  # The planar arm's task: the thesis' circle (r = 0.3 m) and rectangle start at the home pose,
  # so they stay within 0.6 m of its TCP; the region is that reach plus a 0.2 m margin, on the
  # home pose's elbow branch (q2, q3 >= 0; the stretched-arm singularity q2 = q3 = 0 lies 1.3 m
  # beyond it). In it sigma_min(J) >= 0.6, so every label is well conditioned.
  planar3r:
    n: 10002
    seed: 0
    damping: 0.01
    sampler: uniform
    split: "0.7,0.15,0.15"
    region: {method: rejection, joints_deg: [null, [0, 130], [0, 130]], radius: 0.8}
  # The Titan II's teleoperation task around the §6.4.3 start pose 0/60/-110/30/0/0 deg, on that
  # pose's branch (method task, the default: reached from it): the Cartesian workspace (TCP within
  # 10 in, tool within 20 deg of the start pose's) and the WAM master's workspace (its joint box
  # home + [0, amplitude_deg], the teleop path's, mapped to the Titan: TCP within 6.2 in, tool turned
  # by up to 37 deg), whichever is larger, plus a margin of 2 in and 5 deg so that the workspace's
  # edge is not the data's edge (ikpipe/region.py).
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
  # The redundant WAM as the master arm (thesis §3.3, its future work): the Titan's task at the same
  # size around the home pose (10 in = 0.254 m, 20 deg) and its own master workspace, plus the same
  # margins (2 in = 0.0508 m, 5 deg); reached from home with the self-motion within 10 deg of the
  # minimum-norm motion from home (the default self_motion_deg), where tracking from home goes.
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
  mlp:          # LM (trainlm), one 2x32 network per J† column, on sin/cos of q2..qn, base rotation exact:
    # on titan2's task region the validation MSE was 1.5e-7 (J† units) against 5.3e-6 for two
    # networks on columns 1-3 and 4-6 at 120 epochs, for 2.6x the training time
    trainer: lm
    loss: mse        # the thesis' trainlm; dls_cost weighs errors by the DLS cost (docs/families.md: the MLP's loss)
    hidden: [32, 32]
    features: sincos
    group_columns: each
    base_rotation: true
    epochs: 60
    max_fail: 25
    seed: 0
  rbf:          # newrbe; the thesis' spread 1.0 makes the 7,002² Gaussian matrix singular here
    design: exact
    base_rotation: true
    regularization: 1.0e-4
    spread_search: true       # by the validation median: MSE is ruled by the few near-singular labels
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
  anfis:        # beyond the thesis: learn on q2..qn, rotate exactly (base_rotation), 45 FCM rules (genfis3)
    # chosen on validation MSE: planar3r 1.4e-7 against 2.3e-6 for a 29-MF grid; titan2 2.9e-7 against
    # 1.4e-5 for 30 rules, 3 epochs and step 0.01 (docs/families.md)
    partition: cluster
    n_rules: 45
    base_rotation: true
    epochs: 10
    step_size: 1.6
    ridge: 1.0e-6
    seed: 0
  fuzzy_ga:     # GA designs the partition, least squares the rule outputs (docs/families.md: the GA reconstruction)
    consequents: least_squares
    base_rotation: true
    mf_bits: auto             # from the input count: 2 inputs 3…33 MFs, 4 inputs 3…9, 5 inputs 3 or 5
    # one input partition for all of a group's J† elements; second-difference smoothing continues the
    # rule tables linearly into the grid cells the working region leaves empty
    shared_partition: true
    smoothing: 1.0e-3
    population: 16
    parents: 8
    generations: 16
    seed: 0

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  # The DLS reference is the minimum-norm solution (the thesis); k > 0 adds the joint-limit null-space
  # term (I - J†J)(-k grad H) (rad²/s; docs/evaluation.md: the DLS of a redundant arm), which only a redundant arm's self-motion feels.
  dls_null_space_gain: 0.0
  timing_repeats: 5
  timing_steps: 200      # per repeat, spread along the path: medians of 5 × 200 calls
  # The named test paths (ikpipe/evaluation/trajectories.py: the keys of each kind), per robot;
  # each starts at the robot's home unless q0_deg says otherwise. planar3r: the thesis' circle
  # (Figure 6-1) and rectangle; titan2: the 3-D path of §6.4.3 at 200 Hz, a circle and a
  # rectangle in tilted planes, and the WAM → Titan II teleoperation loop of §3.3.
  trajectories:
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
    # wam7: the Titan's 3-D path and circle at the same size in metres (6/4/5 in, r = 5 in) from
    # the home pose, and the §3.3 master motion itself as the WAM's own path
    wam7:
      path3d: {amplitude: [0.1524, 0.1016, 0.127], duration: 20.0, dt: 0.005}
      circle: {radius: 0.127, center_angle_deg: 90.0, yaw_deg: 0.0, tilt_deg: 0.0, duration: 10.0, dt: 0.005}
      teleop: {master: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
               harmonics: [1, 2, 1, 2, 1, 2, 1], motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0],
               duration: 20.0, dt: 0.005}
  # The generalisation suite: seeded random smooth closed paths (3 harmonics, orientation held)
  # from random start configurations inside the dataset's working region, tracked open and
  # closed loop; amplitude bounds the offset, speed the peak linear speed (robot units). Paths
  # the exact DLS cannot follow (joint limits, leaving the region) are dropped and counted.
  suite:
    count: 24
    seed: 0
    duration: 10.0
    by_robot:
      planar3r: {dt: 0.01, amplitude: 0.3, speed: 0.3}
      titan2: {dt: 0.005, amplitude: 6.0, speed: 6.0}
      wam7: {dt: 0.005, amplitude: 0.15, speed: 0.15}   # the Titan's, in metres

# export.<family>: formats (text, c, onnx) and the ONNX float type. Every family has text and
# C exporters, only mlp an ONNX one. DLS labels reach ±1/(2λ) = ±50 near singularities, so a trained net's
# outputs span ~100 units: float32 rounding then exceeds the 1e-5 check (8.4e-5 measured
# on planar3r), and the graphs are exported in float64 (checked to 1e-10).
export:
  mlp: {formats: "text,c,onnx", onnx_dtype: float64}
  rbf: {formats: "text,c"}
  grnn: {formats: "text,c"}
  anfis: {formats: "text,c"}
  fuzzy_ga: {formats: "text,c"}
