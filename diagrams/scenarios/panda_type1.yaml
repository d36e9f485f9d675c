# Paper section 3, Type 1 experiment (Fig. 2; reading notes section 7.1).
# From the "ready" posture the task point is commanded 0.8 m along +X, +Y, -Y
# and +Z in turn, each goal outside the reachable workspace, with the initial
# orientation held. Each goal: move in 2 s (minimum jerk), hold 2 s, return in
# 2 s, hold 2 s; 32 s in all. Expected: the arm stretches to the workspace
# boundary (the outstretched-elbow Type 1 singularity), settles there with a
# steady-state position error and retracts; joint 4 torque stays smooth with
# the strategy and spikes without it.
name: panda_type1
description: Panda, Type 1 - straight-line goals outside the workspace in +X, +Y, -Y, +Z
robot: panda
q0: ready
duration: 32.0
controller: paper
paper_joint: 4
trajectory:
- {type: move, offset: [0.8, 0.0, 0.0], duration: 2.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 2.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.8, 0.0], duration: 2.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 2.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, -0.8, 0.0], duration: 2.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 2.0}
- {type: hold, duration: 2.0}
- {type: move, offset: [0.0, 0.0, 0.8], duration: 2.0}
- {type: hold, duration: 2.0}
- {type: return, duration: 2.0}
- {type: hold, duration: 2.0}
controller_params:
  # A wider neighbourhood than the default (0.01) so that the strategy takes
  # over before the outstretched elbow; degenerate singular values are
  # grouped within 5 % of sigma_1.
  classifier: {lambda_min: 0.05, degeneracy_gap: 0.05}
