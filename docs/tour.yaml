# The task of README's tour: the UR5 (tests/robots/ur5_robot.urdf) around a reference posture.
sample:
  ur5:
    damping: 0.01
    region: {reference_deg: [0, -60, 90, -120, -90, 0], radius: 0.14, cone_deg: 25}
eval:
  trajectories:
    ur5:
      circle: {radius: 0.05, center_angle_deg: 0, yaw_deg: 0, tilt_deg: 0, duration: 4.0, dt: 0.01,
               q0_deg: [0, -60, 90, -120, -90, 0]}
  suite: {count: 8, seed: 0, duration: 4.0, by_robot: {ur5: {dt: 0.01, amplitude: 0.05, speed: 0.05}}}
