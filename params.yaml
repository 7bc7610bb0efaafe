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
  mlp:          # LM (trainlm) on q2, q3 with the base rotation applied exactly
    trainer: lm
    hidden: [20, 20, 20]
    base_rotation: true
    epochs: 300
    max_fail: 25
    seed: 0
    by_robot:
      titan2: {features: sincos, hidden: [24, 24], epochs: 120}
  rbf:          # newrbe; the thesis' spread 1.0 makes the 7,002² Gaussian matrix singular here
    design: exact
    base_rotation: true
    regularization: 1.0e-4
    spread_search: true       # by the validation median: MSE is ruled by the few near-singular labels
    spread_metric: median_abs
    spread_grid: [0.05, 0.07, 0.1, 0.12, 0.15, 0.2]
    seed: 0
    by_robot:
      titan2: {spread_grid: [0.3, 0.5, 0.7, 1.0]}
  grnn:         # newgrnn with the spread chosen on the validation split
    base_rotation: true
    spread_search: true
    spread_metric: median_abs
    spread_grid: [0.01, 0.02, 0.03, 0.05, 0.07, 0.1]
    seed: 0
    by_robot:
      titan2: {spread_grid: [0.1, 0.2, 0.3, 0.5, 0.7]}
  anfis:        # beyond the thesis: learn on q2, q3 and rotate exactly (base_rotation), 29 MFs each
    n_mfs: 29
    base_rotation: true
    epochs: 30
    seed: 0
    by_robot:
      titan2: {partition: cluster, n_rules: 30, n_mfs: 9, epochs: 3, ridge: 1.0e-6}
  fuzzy_ga:     # GA designs the partition, least squares the rule outputs (README: reconstruction)
    consequents: least_squares
    base_rotation: true
    mf_bits: 4    # 3…33 MFs per input (the thesis' 2 bits give 3…9): two inputs, up to 1,089 rules
    population: 20
    parents: 10
    generations: 20
    seed: 0
    by_robot:
      # least-squares consequents over a 5-input grid take ~8 s per generation and system here
      titan2: {consequents: characteristic, mf_bits: 2, population: 10, parents: 5, generations: 10}

eval:
  modes: [open, closed]
  closed_loop_gain: 10.0
  timing_repeats: 5
  timing_steps: 500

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
