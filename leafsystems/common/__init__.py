"""Helpers every skill shares: argument checks (:mod:`.checks`), SE(3) maths and pose servos (:mod:`.se3`),
atomic file I/O of arrays and JSON (:mod:`.io`), and TCP inverse kinematics (:mod:`.kinematics`)."""
