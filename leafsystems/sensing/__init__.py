"""Sensing and low-level control of the FANUC station: the F/T sensor (:mod:`.wrench` maths, :mod:`.ft_sensor`
system), the Cartesian / force-control interface (:mod:`.cartesian` maths, :mod:`.cartesian_controller` system), the
parallel gripper's command (:mod:`.gripper`), the TCP pose follower (:mod:`.pose_follower`) and the force-controlled
press of the station demo (:mod:`.press_sequencer`)."""
