# Paper section 3, simultaneous Type 1 and Type 2 (Fig. 4; reading notes
# section 7.3), on the simulated PUMA 560.
# Start: "elbow_wrist_double", elbow lock (Type 1) and wrist lock with q4 = 0
# (Type 2) at once: two zero, degenerate singular values.
# The task point is the wrist centre (the origin of DH frame 6, 56.25 mm
# behind the flange along z6), as in Corke's model: its position depends on
# q1-q3 only and the orientation on q4-q6, so the lost translation (elbow,
# Type 1) and the lost rotation (wrist, Type 2) are separate task directions
# and each strategy acts on its own.
# Goal: the position moves by [0.4, 0.3, 0.2] m (outside the workspace) and
# the orientation turns 0.4 rad about the world axis [0.296, -0.955, 0] (the
# joint-5 axis at the start), both in 2 s (minimum jerk), then held for 4 s.
# Expected: both directions classified, both strategies active, orientation
# error to 0 and a steady-state position error at the workspace boundary.
# The controller parameters are the PUMA's defaults (diagrams.controller).
name: puma_multi
description: PUMA 560, Type 1 + Type 2 - a goal pose from the elbow-and-wrist double singularity
robot: puma560
q0: elbow_wrist_double
tool_offset: [0.0, 0.0, -0.05625]
duration: 8.0
controller: paper
paper_joint: 3
trajectory:
- type: move
  offset: [0.4, 0.3, 0.2]
  rotation_axis: [0.296, -0.955, 0.0]
  rotation_angle: 0.4
  duration: 2.0
- {type: hold, duration: 6.0}
