# Paper section 3, Type 2 experiment (Fig. 3; reading notes section 7.2).
# The Panda starts with axes 1, 3 and 7 collinear (named pose "axes137"), a
# Type 2 singularity: holding the initial orientation while moving in +-Y is
# exactly the lost motion. After 0.5 s at rest the task point follows
# 0.1 m sin(2 pi t / 6 s) along Y for 2 cycles (the envelope rises and falls
# over a quarter period, see core/trajectories.py), orientation held,
# passing through the singularity and in and out of its neighbourhood.
# Expected: accurate tracking once the strategy has rotated the singular
# direction away; joint 5 torque smooth with the strategy, spiky without.
# Why these numbers:
# - 0.1 m over 6 s (peak 0.1 m/s): near sigma ~ 0.03 a task speed of
#   0.24 m/s (0.15 m over 4 s) needs joint speeds of about 8 rad/s, which
#   the constraint layer would slow.
# - axes137 is the only Type 2 family inside the Panda's joint limits we
#   found; its q4 = -0.2256 rad is fixed by the geometry (models/panda.py:
#   axes137_q4_q6), 0.156 rad from joint 4's upper limit, next to a second
#   weak direction (sigma_5 = 0.035). q1, q3 and q7 change neither. The
#   constraint layer keeps q4 off its limit.
# - q_nominal axes137: the null-space posture task holds the start posture
#   instead of pulling the arm toward "ready", far from it.
# The controller parameters are the Panda's defaults (diagrams.controller).
name: panda_type2
description: Panda, Type 2 - a +-Y sinusoid from the axes-1-3-7 singularity
robot: panda
q0: axes137
q_nominal: axes137
duration: 12.5
controller: paper
paper_joint: 5
trajectory:
- {type: hold, duration: 0.5}
- {type: sinusoid, amplitude: [0.0, 0.1, 0.0], period: 6.0, cycles: 2}
