# python -m scenarios.rope_manipulation --config scenarios/rope_manipulation_frame_drop.yaml: the three tasks with 10 %
# of the overhead camera's frames dropped before the observer (it flags them and holds; an observation waits up to
# 5 frames for a registered one).  summary.tasks.NAME.faults counts them; compare success_rate with the run without
# the config (docs/notes/deformable.md, "Camera faults").
camera_faults:
  drop_rate: 0.1
