# The paper's Type 2 experiment (section 3, Fig. 3) on the UR5 (models/ur5.py,
# example-robot-data's URDF as published).
# Start: "wrist_lock", q = (0.3, -1.2, 1.5, -0.8, 0, 0.4): q5 = 0 puts the axes
# of joints 4 and 6 parallel (with those of joints 2 and 3, all normal to the
# arm's plane), a Type 2 singularity (|d_s| ~ 1e-17; tests/test_model_ur5.py
# checks it against a DH-only computation). The lost task direction is a
# translation along the tool axis (normal to the arm's plane, world
# (sin 0.3, -cos 0.3, 0) = (0.296, -0.955, 0)) combined with a rotation:
# moving along the tool axis with the orientation held is exactly the lost
# motion, as moving in +-Y is at the Panda's axes137.
# After 0.5 s at rest the task point (tool0) follows 0.1 m sin(2 pi t / 6 s)
# along that axis for 2 cycles (the envelope rises and falls over a quarter
# period, core/trajectories.py), orientation held.
# Expected: the Type 2 strategy rotates the singular direction away (q5 leaves
# 0), then accurate tracking; the wrist's torque smooth.
# Why these numbers:
# - amplitude [0.0296, -0.0955, 0] m: 0.1 m (the paper's) along the tool
#   axis at the start; period 6 s and 2 cycles as in panda_type2 (peak
#   0.105 m/s, a tenth of the UR5's 1 m/s task speed limit, models/ur5.py);
# - the joints stay far inside the URDF's limits (+-2 pi; q3 +-pi): q3 starts
#   1.64 rad from its limit, the others more than 5 rad from theirs;
# - q_nominal wrist_lock: the posture target is the start (unused on a
#   six-joint arm, which has no null space; set so that a redundant copy of
#   this file would hold the start posture).
# - paper_joint 5: the joint whose angle defines the singularity.
# The controller parameters are the UR5's defaults (diagrams.controller).
name: ur5_wrist
description: UR5, Type 2 - a sinusoid along the tool axis from the wrist singularity (q5 = 0)
robot: ur5
q0: wrist_lock
q_nominal: wrist_lock
duration: 12.5
controller: paper
paper_joint: 5
trajectory:
- {type: hold, duration: 0.5}
- {type: sinusoid, amplitude: [0.0296, -0.0955, 0.0], period: 6.0, cycles: 2}
