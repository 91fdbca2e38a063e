"""Ch. 6, deformable objects: rope perception (:mod:`.perception` maths, :mod:`.rope_cloud` system), the SPR observer
(:mod:`.observer` maths, :mod:`.observer_system` system), the rope skills' SPR settings (:mod:`.spr_settings`) and the
task planner by similarity (:mod:`.task_planner`)."""
