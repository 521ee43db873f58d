# The mobile platform's workspace (a camera frustum, 3 cm voxels) reached by robots of 2 to 5
# joints: which count gives the shortest robot? Every joint is the paper's second or third
# joint (r_min 8.3 cm); the last one carries the 36-60 cm top.
name: mobile_platform_joints
workspace:
  builtin: mobile_platform
robot:
  base_position: [0, 0, 0]
  base_tangent: [0, 1, 0]
  base_normal: [0, 0, 1]
  joints:
    count: [2, 5]
    joint: {base: [4, 30], spine: [2.173, 26.076], r_min: 8.3}
    last: {top: [36, 60]}
objective: total_length
alpha: 95
