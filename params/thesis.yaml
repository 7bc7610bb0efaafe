# The thesis' sizes (chapters 5 and 6): run with
#   ikpipe preset params/thesis.yaml | xargs -d '\n' dvc exp run --temp
# Hours on a 2-core machine, dominated by LM on the Titan's four networks (docs/discussion.md).
families: [mlp, rbf, grnn, anfis, fuzzy_ga]
urdf_robots: {}   # no robot declared by its URDF (params.yaml: urdf_robots)

sample:   # §5.2.1: 10,000 random + the 2 corner configurations; §6.4.2: 15,000 for the Titan
  planar3r: {n: 10002, seed: 0, damping: 0.01, sampler: uniform, split: "0.8,0.1,0.1"}
  titan2: {n: 15000, seed: 0, damping: 0.01, sampler: uniform, split: "0.8,0.1,0.1"}

train:
  mlp:          # §6.3.1: 4 hidden layers of 30 tansig, purelin output, LM (trainlm)
    trainer: lm
    hidden: [30, 30, 30, 30]
    epochs: 1000
    max_fail: 6
    drop_invariant_inputs: false   # the thesis fed every joint angle
    seed: 0
    by_robot:   # §6.4.2, Figures 6-17/6-18, Appendix E: four networks, 10,260 weights, 450 biases
      titan2:
        group_columns: [[1, 2, 3], [4], [5], [6]]
        hidden: [[18, 18, 18], [30, 30, 30, 30], [30, 30, 30, 30], [30, 30, 30, 30]]
  rbf:          # §6.3.2: newrbe, spread 1.0 (the thesis could fit only 5,000 samples in memory).
    design: exact  # At spread 1.0 the Gaussian matrix is numerically singular; ikpipe refuses
    spread: 1.0    # that, so a small ridge makes the thesis' spread solvable.
    regularization: 1.0e-3
    drop_invariant_inputs: false   # the thesis fed every joint angle
    seed: 0
  grnn:         # §6.3.2: newgrnn, spread 0.2, all 10,002 samples
    spread: 0.2
    drop_invariant_inputs: false   # the thesis fed every joint angle
    seed: 0
  anfis:        # Table 6-1: 9 triangular MFs per input, 3 inputs (9-9-9), linear consequents
    n_mfs: 9
    epochs: 30
    drop_invariant_inputs: false   # the thesis fed every joint angle
    seed: 0
    by_robot:   # 9^6 rules would not fit: clustered rule base (genfis3)
      titan2: {partition: cluster, n_rules: 60, ridge: 1.0e-6}
  fuzzy_ga:     # §6.2.2: a hundred generations per run
    population: 40
    generations: 100
    drop_invariant_inputs: false   # the thesis fed every joint angle
    seed: 0

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  timing_repeats: 5
  timing_steps: 500
  suite: null       # the thesis tracks its named paths only (§6.3, §6.4.3); ikpipe's random suite is not its setup
  trajectories:   # Figure 6-1's circle and the rectangle (planar3r); §6.4.3's 3-D path at 200 Hz (titan2)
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

export:    # float64 ONNX: trained nets' outputs span ~100 units, beyond float32's 1e-5 check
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
