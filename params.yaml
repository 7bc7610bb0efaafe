# ikpipe study parameters (default preset: every family on planar3r and titan2 within
# ~30 minutes on a 2-core machine). Presets: params/thesis.yaml (the thesis' sizes),
# params/smoke.yaml (tiny, for CI). Degrees in robot files and here, radians in the code.

robots: [planar3r, titan2]
families: [mlp, rbf, grnn, anfis, fuzzy_ga]

# one entry per robot in `robots` (the sample stage iterates over these keys)
sample:
  planar3r: {n: 10002, seed: 0, damping: 0.01, sampler: uniform, split: "0.7,0.15,0.15"}
  titan2: {n: 15000, seed: 0, damping: 0.01, sampler: uniform, split: "0.7,0.15,0.15"}

train:
  mlp:
    trainer: lm
    hidden: [20, 20]
    epochs: 300
    max_fail: 6
    seed: 0
    by_robot:
      titan2: {features: sincos, base_rotation: true, hidden: [24, 24], epochs: 150}
  rbf:
    design: exact
    spread: 1.0
    seed: 0
  grnn:
    spread: 0.2
    seed: 0
  anfis:        # beyond the thesis: learn on q2, q3 and rotate exactly (base_rotation), 29 MFs each
    n_mfs: 29
    base_rotation: true
    epochs: 30
    seed: 0
    by_robot:
      titan2: {partition: cluster, n_rules: 30, n_mfs: 9, epochs: 3}
  fuzzy_ga:     # GA designs the partition, least squares the rule outputs (README: reconstruction)
    consequents: least_squares
    base_rotation: true
    population: 20
    parents: 10
    generations: 20
    seed: 0
    by_robot:
      titan2: {population: 10, parents: 5, generations: 4}

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  timing_repeats: 5
  timing_steps: 500

# export.<family>: formats (text, c, onnx) and the ONNX float type. Only mlp has text and
# ONNX exporters; the Titan's J† spans tens of units, beyond float32's 1e-5 check, so
# its ONNX graph is float64.
export:
  mlp: {formats: "text,c,onnx", onnx_dtype: float32, by_robot: {titan2: {onnx_dtype: float64}}}
  rbf: {formats: c}
  grnn: {formats: c}
  anfis: {formats: c}
  fuzzy_ga: {formats: c}
