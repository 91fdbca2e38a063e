"""Ch. 6, deformable objects: rope perception (:mod:`.perception` maths, :mod:`.rope_cloud` system), the SPR observer
(:mod:`.observer` maths, :mod:`.observer_system` system), the rope skills' SPR settings (:mod:`.spr_settings`), the
task planner by similarity (:mod:`.task_planner`), the observer's first estimate from a cloud (:mod:`.initialization`),
shaping a rope to a sketch (:mod:`.shape_planner`) and knot verification (:mod:`.knots`)."""
