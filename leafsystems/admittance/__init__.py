"""Ch. 3, the learned admittance: demonstrations and their processing (:mod:`.demonstration`), the scripted expert
(:mod:`.expert` maths, :mod:`.demonstrator` systems with motion capture), GMR and its 6-D embedding (:mod:`.gmr`),
Theorem 1's certificate and the sampled-data check (:mod:`.stability`), the stable-by-construction fit
(:mod:`.stable_fit`), the admittance controller (:mod:`.controller`) and the alignment → insertion hand-over
(:mod:`.handover`)."""
