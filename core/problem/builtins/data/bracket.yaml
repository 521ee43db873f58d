# An L-bracket exported from a CAD program in millimetres, its origin at a corner of the
# plate (bracket_mm.stl, 300 x 200 x 180 mm). The placement block puts it in the robot's
# frame, cm: scale (mm to cm), then turn it 90 degrees about z, then move it 60 cm along x,
# 5 cm along the robot's base tangent (+y) and 9 cm down, beside the robot.
name: bracket
workspace:
  file: bracket_mm.stl
  units: mm
  rotation: [0, 0, 90]        # intrinsic XYZ Euler angles, degrees
  translation: [60, 5, -9]   # cm, robot frame, after the rotation
  pitch: 1.0
robot:
  base_position: [0, 0, 0]
  base_tangent: [0, 1, 0]
  base_normal: [0, 0, 1]
  joints:                     # the paper's 3-joint robot
    - {base: [4, 30], spine: [2.675, 32.1], r_min: 10.22}
    - {base: [4, 30], spine: [2.173, 26.076], r_min: 8.3}
    - {base: [4, 30], spine: [2.173, 26.076], top: [36, 60], r_min: 8.3}
objective: total_length
alpha: 95
