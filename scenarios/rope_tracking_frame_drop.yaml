# python -m scenarios.rope_tracking --config scenarios/rope_tracking_frame_drop.yaml --out out/rope_tracking_frame_drop:
# the tracking sequence with 10 % of the depth frames dropped (no cloud reaches the observer; each frame
# independently, from the faults' own seed; five seeds, fault_draws).  The spr observer runs on every condition once
# more per seed, a missed frame held and predicted by its virtual rope; summary.faults compares the errors with those
# without (docs/notes/deformable.md, "Camera faults").
camera_faults:
  drop_rate: 0.1
