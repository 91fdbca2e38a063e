# python -m scenarios.rope_tracking --config scenarios/rope_tracking_frame_delay.yaml --out out/rope_tracking_frame_delay:
# the tracking sequence with 10 % of the depth frames dropped and 10 % of the others delivered one frame late (the
# cloud of the frame before); summary.faults compares the errors with those without (docs/notes/deformable.md,
# "Camera faults").
camera_faults:
  drop_rate: 0.1
  delay_frames: 1
  delay_rate: 0.1
