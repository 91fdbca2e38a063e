"""The skills, one subpackage each: its maths as plain numpy modules, its LeafSystem(s) as thin wrappers.

- :mod:`leafsystems.common`: argument checks, SE(3) helpers and pose servos, atomic I/O, IK, one-BLAS-thread guard.
- :mod:`leafsystems.sensing`: the F/T sensor, the Cartesian / force-control interface, the gripper, the pose
  follower and the force-controlled press.
- :mod:`leafsystems.alignment` (Ch. 2): the three-point contact model, the F/T misalignment estimator, the motions
  and the sequencer of the alignment skill.
- :mod:`leafsystems.admittance` (Ch. 3): demonstrations and their processing, the scripted expert, GMR, Theorem 1's
  certificate, the stable fit, the admittance controller and the hand-over from the alignment.
- :mod:`leafsystems.registration` (Ch. 4, 5): Structure Preserved Registration in its parts, the similarity η, pose
  transfer, the analogy memory, benchmark shapes and peer methods.
- :mod:`leafsystems.deformable` (Ch. 6): rope perception, the SPR observer, the task planner by similarity.
- :mod:`leafsystems.replanning` (Ch. 7): trajectory warping with Theorem 2's check, path planning, configuration-time
  and tangent-space transfer.
"""
