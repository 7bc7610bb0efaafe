# Tiny preset for CI: the whole pipeline end to end in a few minutes on 2 cores.
#   ikpipe preset params/smoke.yaml | xargs -d '\n' dvc exp run        (as .ci/smoke_pipeline does)
families: [mlp, rbf, grnn, anfis, fuzzy_ga]
urdf_robots: {}   # no robot declared by its URDF (params.yaml: urdf_robots)

sample:
  planar3r:
    {n: 500, seed: 0, damping: 0.01, sampler: uniform, split: "0.7,0.15,0.15",
     region: {method: rejection, joints_deg: [null, [0, 130], [0, 130]], radius: 0.8}}
  titan2:
    {n: 500, seed: 0, damping: 0.01, sampler: uniform, split: "0.7,0.15,0.15",
     region: {reference_deg: [0, 60, -110, 30, 0, 0], radius: 12.0, cone_deg: 25.0}}   # method: task

train:
  mlp:
    trainer: lm
    hidden: [8]
    epochs: 10
    seed: 0
    by_robot:
      titan2: {features: sincos, base_rotation: true}
  rbf:
    design: exact
    base_rotation: true
    spread: 0.1
    regularization: 1.0e-3
    seed: 0
  grnn:
    base_rotation: true
    spread: 0.2
    seed: 0
  anfis:
    n_mfs: 3
    epochs: 2
    workers: 1
    seed: 0
    by_robot:
      titan2: {partition: cluster, n_rules: 4, ridge: 1.0e-6}
  fuzzy_ga:
    population: 6
    parents: 3
    elitism: 1
    generations: 3
    seed: 0

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  timing_repeats: 1
  timing_steps: 20
  suite: {count: 4, duration: 2.0, by_robot: {titan2: {dt: 0.005, amplitude: 6.0, speed: 6.0}}}   # the Titan's unit is the inch
  trajectories:   # shortened: one path per robot, and the teleop loop
    planar3r:
      circle: {radius: 0.3, center_angle_deg: 0.0, yaw_deg: 0.0, tilt_deg: 0.0, duration: 2.0, dt: 0.01}
    titan2:
      path3d: {amplitude: [6.0, 4.0, 5.0], duration: 2.0, dt: 0.005}
      teleop: {master: wam7, amplitude_deg: [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0],
               harmonics: [1, 2, 1, 2, 1, 2, 1], motion_scale: 1.0, base_rotation_deg: [0.0, 0.0, 0.0],
               duration: 1.0, dt: 0.005}

# export.<family>: formats (text, c, onnx) and the ONNX float type. Every family has text and
# C exporters, only mlp an ONNX one; the Titan's J† spans tens of units, beyond float32's 1e-5 check, so
# its ONNX graph is float64.
export:
  mlp: {formats: "text,c,onnx", onnx_dtype: float32, by_robot: {titan2: {onnx_dtype: float64}}}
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
    planar3r: {paths: [circle]}
