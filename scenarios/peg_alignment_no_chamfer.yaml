# The chamfer measurement of issue #4: the same scenario on a bore without the 1 mm chamfer (same sampled hole poses
# for the same --seed and trial index).  Without a chamfer the lead-through already places the peg in the bore mouth
# (lead_through_start: the three-point pose, offset toward the far rim and lifted 0.3 mm), so nothing else changes.
#   .venv/bin/python -m scenarios.peg_alignment --config scenarios/peg_alignment_no_chamfer.yaml --trials 10 \
#       --jobs 1 --no-replay --out out/peg_alignment_no_chamfer
# Measured (seed 0, trials 0-9, against the same trials of the chamfered 100-trial run): 10/10 inserted, mean |tilt
# error| 0.368° (chamfered 0.377°), mean |position error| 0.028 mm (0.033 mm), μ* 0.2476 (0.2479); per trial the two
# agree within 0.1° except the 7° hole (the sweep ran 7° further without the chamfer).  The three contacts sit on the
# bore's rim circle either way (with the chamfer it is the chamfer-bore junction, 1 mm down), so the chamfer guides
# the peg in (Eq. 2.1) but does not change the estimate.  Deepest penetration 29.5 µm (12-13 µm with the chamfer).
station:
  hole:
    chamfer_mm: 0.0
