name: planar3r
description: >-
  3-DOF planar arm of the thesis' method comparison (Table 5-1, §5.1): three 1 m
  links, joint limits ±130° (§5.1), elbow-up home 18°/70°/70°, task x, y (eq. 5.3).
convention: standard-dh        # A_i = Rz(θ_i + offset_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)
length_unit: m
task: [x, y]
home_deg: [18, 70, 70]
joints:
  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, offset_deg: 0, min_deg: -130, max_deg: 130}
  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, offset_deg: 0, min_deg: -130, max_deg: 130}
  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, offset_deg: 0, min_deg: -130, max_deg: 130}
