name: wam7
description: >-
  Barrett WAM 7-DOF master arm (thesis Tables 3-1 and 3-2), metres; redundant for
  the 6-D task. Where Appendix A disagrees with Table 3-1 this file follows the
  table: Appendix A's A_4^3 has the signs of its first two rows' sine terms
  flipped relative to eq. 2.6 with α_4 = -π/2, and it places d = 0.1547 in A_5^4,
  whereas the table gives d_6 = 0.1514 (and θ_5 - π/2, θ_6 - π/2 offsets).
  The home pose is ours (the thesis gives none): shoulder 45°, elbow 45°, wrist
  45°, the best-conditioned pose of a coarse grid search (condition number of the
  6x7 Jacobian ≈ 10), well away from the shoulder and wrist singularities.
convention: standard-dh        # A_i = Rz(θ_i + offset_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)
length_unit: m
task: [x, y, z, wx, wy, wz]
home_deg: [0, 45, 0, 45, 45, 0, 0]
joints:
  - {type: revolute, a: 0,     alpha_deg: -90, d: 0,      offset_deg: 0,   min_deg: -150, max_deg: 150}
  - {type: revolute, a: 0,     alpha_deg: 90,  d: 0,      offset_deg: 0,   min_deg: -113, max_deg: 113}
  - {type: revolute, a: 0.045, alpha_deg: -90, d: 0.55,   offset_deg: 0,   min_deg: -157, max_deg: 157}
  - {type: revolute, a: 0.4,   alpha_deg: -90, d: 0,      offset_deg: 0,   min_deg: -50,  max_deg: 180}
  - {type: revolute, a: 0,     alpha_deg: 90,  d: 0,      offset_deg: -90, min_deg: -160, max_deg: 160}
  - {type: revolute, a: 0,     alpha_deg: -90, d: 0.1514, offset_deg: -90, min_deg: -160, max_deg: 160}
  - {type: revolute, a: 0,     alpha_deg: 0,   d: 0,      offset_deg: 0,   min_deg: -150, max_deg: 150}
