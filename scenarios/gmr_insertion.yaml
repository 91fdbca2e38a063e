# Defaults of python -m scenarios.gmr_insertion (override with --config FILE).
# A trial stops at 3.2 s: the feed caps 20 mm at 2.0 s and successful insertions end before 3.2 s
# (docs/notes/admittance.md).
timeout_s: 3.2
# The demonstrator on the same starts beside the learned and the baseline blocks: the upper bound of imitation.
policies: [learned, baseline, demonstrator]
