# python -m scenarios.grasping --config scenarios/grasping_frame_drop.yaml: the grasping trials with 10 % of each
# depth camera's frames dropped (each camera and frame independently, a seed per trial); a capture reads a camera
# again at its next frame (up to 3) and fuses what arrived.  summary.faults counts them; compare the lifted count
# with the run without the config (docs/notes/grasping.md, "Camera faults").
cell:
  camera_faults:
    drop_rate: 0.1
