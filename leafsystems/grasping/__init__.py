"""Ch. 5, grasping by analogy (Sec. 5.3): segmentation of the two depth cameras' clouds (:mod:`.segmentation` maths,
:mod:`.cloud_system` systems: background mask and cloud fusion), the grasp database H of Eq. (5.2b)
(:mod:`.database`), the rigid pre-alignment and the maps the transfer goes through (:mod:`.alignment`), the two
baselines, rigid ICP and CPD (:mod:`.baselines`), classification by the dissimilarity of Eqs. (5.6)-(5.8)
(:mod:`.classification`), the grasp map and isotropy index of Eq. (5.9) (:mod:`.rating`), the orientation search of
Eq. (5.10) (:mod:`.refinement`) and the planner that chains transfer (5.3)-(5.5), rating, fall-back and refinement
(:mod:`.planner`).  The pose transfer itself is :func:`leafsystems.registration.transfer.transfer_poses`."""
