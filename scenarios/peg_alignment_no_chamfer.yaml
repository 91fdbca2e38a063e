# The chamfer measurement of issue #4: the same scenario on a bore without the 1 mm chamfer (same sampled hole poses
# for the same --seed and trial index).  Without a chamfer the lead-through already places the peg in the bore mouth
# (lead_through_start: the three-point pose, offset toward the far rim and lifted 0.3 mm), so nothing else changes.
#   .venv/bin/python -m scenarios.peg_alignment --config scenarios/peg_alignment_no_chamfer.yaml --trials 10 \
#       --jobs 1 --no-replay --out out/peg_alignment_no_chamfer
# Measured figures: docs/results.md (Ch. 2); the comparison with the chamfered run: docs/notes/alignment.md.
station:
  hole:
    chamfer_mm: 0.0
