"""Builders of every plant, rig and cell a scenario simulates: the station (:mod:`.station`), the rope station
(:mod:`.rope_station`), cameras (:mod:`.cameras`), the press cell (:mod:`.press_cell`), the alignment cell
(:mod:`.alignment_cell`), the insertion rig (:mod:`.insertion_rig`), the assembly cell (:mod:`.assembly_cell`), the
rope cell (:mod:`.rope_cell`), the rope-tracking rig (:mod:`.rope_tracking_rig`), the planning world
(:mod:`.planning_world`) and evaluation monitors (:mod:`.monitors`)."""
