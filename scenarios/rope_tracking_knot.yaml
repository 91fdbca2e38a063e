# Tracking a rope tied into a knot (Fig. 6.9; python -m scenarios.rope_tracking --config scenarios/rope_tracking_knot.yaml
# --out out/rope_tracking_knot): three point hands (a person's fingers) tie an overhand knot (a trefoil) in the limp
# 1 m rope and pull it tight (diagrams.rope_tracking_rig.OverhandScript); the top strand hides the bottom one at each
# crossing and the strands touch.  The rope starts straight along +x from (-0.5, 0) (waypoint row 0).  The occluder
# hides the standing part (about 30 % of the rope) rather than the knot.  Every observer's virtual rope has
# self-contact (a knot's strands keep their over/under order in the physics refinement).
sequence: overhand
waypoint_t: [0.0, 1.0]
waypoint_x: [-0.50, -0.50]
waypoint_y: [0.00, 0.00]
waypoint_z: [0.006, 0.006]
occlusion_center: [-0.30, 0.0]
self_contact: true
