name: titan2
description: >-
  Schilling Titan II hydraulic slave arm (thesis Tables 3-3 and 3-4), inches.
  Appendix B's A_2^1 carries d_2 terms that Table 3-3 does not have (d_2 = 0);
  this file follows the table. Joint 6 (roll) is continuous; its ±180° limits are
  used for sampling only.
convention: standard-dh        # A_i = Rz(θ_i + offset_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)
length_unit: inch
task: [x, y, z, wx, wy, wz]
home_deg: [0, 60, -110, 30, 0, 0]    # §6.4.3
joints:
  - {type: revolute, a: 4.77, alpha_deg: 90,  d: 7.67, offset_deg: 0,  min_deg: -135, max_deg: 135}   # azimuth
  - {type: revolute, a: 33.5, alpha_deg: 0,   d: 0,    offset_deg: 0,  min_deg: -41.4, max_deg: 78.8}  # shoulder
  - {type: revolute, a: 19.0, alpha_deg: 0,   d: 0,    offset_deg: 0,  min_deg: -180, max_deg: 90}     # elbow
  - {type: revolute, a: 5.25, alpha_deg: -90, d: 0,    offset_deg: 0,  min_deg: -90,  max_deg: 90}     # pitch
  - {type: revolute, a: 0,    alpha_deg: 90,  d: 0,    offset_deg: 90, min_deg: -90,  max_deg: 90}     # yaw
  - {type: revolute, a: 0,    alpha_deg: 0,   d: 7.61, offset_deg: 0,  continuous: true, min_deg: -180, max_deg: 180}  # roll
