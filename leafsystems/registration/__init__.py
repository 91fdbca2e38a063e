"""Ch. 4, Structure Preserved Registration and the analogy loop: parameters and result (:mod:`.params`), the kernel
(:mod:`.kernel`), the local structure (:mod:`.local_structure`), E- and M-steps (:mod:`.estep`, :mod:`.mstep`), the EM
(:mod:`.spr`, entry point :func:`leafsystems.registration.spr.register`), the similarity η (:mod:`.similarity`), pose
transfer (:mod:`.transfer`), the analogy memory (:mod:`.analogy`), benchmark shapes (:mod:`.shapes`) and peer
methods (:mod:`.peers`)."""
