"""Ch. 7, re-planning by analogy: trajectory warping with Theorem 2's check (:mod:`.warping` maths, :mod:`.warper`
system), path planning by trajectory optimisation (:mod:`.planner`), configuration-time transfer (:mod:`.config_time`)
and tangent-space transfer, T-SPR (:mod:`.tangent_space`)."""
