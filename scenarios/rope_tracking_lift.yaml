# The earlier tracking sequence (python -m scenarios.rope_tracking --config scenarios/rope_tracking_lift.yaml):
# Sec. 6.4's stiff rope (0.5 N·m/rad per joint, a springy rod), no self-crossing: 0-3 s sideways (a bend), 3-6 s
# forward (a hook), 6-7.5 s lift the end 25 cm (a hanging, 3-D rope), 7.5-10 s above the rope's own body, 10-13 s
# lower while passing it (the lifted part drags the body along: no crossing), 13-16 s drag, 16-18 s rest.
bending_stiffness: 0.5
waypoint_t: [0.0, 3.0, 6.0, 7.5, 10.0, 13.0, 16.0, 18.0]
waypoint_x: [-0.50, -0.40, -0.10, -0.10, 0.10, 0.20, 0.00, 0.00]
waypoint_y: [0.00, 0.18, 0.20, 0.20, 0.02, -0.15, -0.25, -0.25]
waypoint_z: [0.006, 0.006, 0.006, 0.25, 0.25, 0.006, 0.006, 0.006]
