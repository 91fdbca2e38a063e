"""Ch. 2, auto-alignment from three-point contact: the contact model and its estimators (:mod:`.contact_model`),
the F/T misalignment estimator system (:mod:`.estimator`), the skill's motions (:mod:`.motions`) and its state machine
(:mod:`.sequencer`)."""
