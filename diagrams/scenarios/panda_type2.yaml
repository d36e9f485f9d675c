# Paper section 3, Type 2 experiment (Fig. 3; reading notes section 7.2).
# The Panda starts with axes 1, 3 and 7 collinear (named pose "axes137"), a
# Type 2 singularity: holding the initial orientation while moving in +-Y is
# exactly the lost motion. After 0.5 s at rest the task point follows
# 0.15 m sin(2 pi t / 4 s) along Y for 3 cycles (the envelope rises and falls
# over a quarter period, see core/trajectories.py), orientation held,
# passing through the singularity and in and out of its neighbourhood.
# Expected: accurate tracking once the strategy has rotated the singular
# direction away; joint 5 torque smooth with the strategy, spiky without.
name: panda_type2
description: Panda, Type 2 - a +-Y sinusoid from the axes-1-3-7 singularity
robot: panda
q0: axes137
duration: 12.5
controller: paper
paper_joint: 5
trajectory:
- {type: hold, duration: 0.5}
- {type: sinusoid, amplitude: [0.0, 0.15, 0.0], period: 4.0, cycles: 3}
controller_params:
  classifier: {lambda_min: 0.05, degeneracy_gap: 0.05}
