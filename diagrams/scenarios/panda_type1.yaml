# Paper section 3, Type 1 experiment (Fig. 2; reading notes section 7.1).
# From the "ready" posture the task point is commanded along +X, +Y, -Y and +Z
# in turn, to goals outside the reachable workspace (0.8 m along X and Y, 0.6 m
# along Z: from "ready" with the flange pointing down, the highest reachable
# point is about 0.36 m up), with the initial orientation held. Each goal:
# move in 4 s (minimum jerk, peak 0.3 m/s), hold 2 s, return in 4 s, hold 2 s;
# 48 s in all. Expected: the arm stretches to the workspace boundary (the
# outstretched-elbow Type 1 singularity), settles there with a steady-state
# position error and retracts; joint 4 torque stays smooth with the strategy
# and spikes without it.
# Why these numbers (measured with singularity-osc simulate): with 2 s moves
# (0.75 m/s peak) the plain OSC part outside the neighbourhood drives the joints
# to 4-5 times their speed limits before the strategy takes over, and +Z 0.8 m
# sends the arm through a reconfiguration with saturated torques on the way up.
name: panda_type1
description: Panda, Type 1 - straight-line goals outside the workspace in +X, +Y, -Y, +Z
robot: panda
q0: ready
duration: 48.0
controller: paper
paper_joint: 4
trajectory:
- {type: move, offset: [0.8, 0.0, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.8, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, -0.8, 0.0], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.0, 0.6], duration: 4.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 4.0}
- {type: hold, duration: 2.0}
controller_params:
  # A wider neighbourhood than the default (0.01): the strategy takes over
  # while the full-task inertia along the lost direction is still moderate
  # (Lambda <= 1/lambda_min = 20), which keeps the switch of torque law small;
  # degenerate singular values are grouped within 5 % of sigma_1.
  classifier: {lambda_min: 0.05, degeneracy_gap: 0.05}
