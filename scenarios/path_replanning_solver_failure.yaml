# python -m scenarios.path_replanning --config scenarios/path_replanning_solver_failure.yaml: the test scenes with
# 10 % of the trajectory optimisations reporting failure whatever SNOPT found (seeded per scene); the executed path
# is the warped plan if verified, else the linear one, else a hold at the start.  summary.faults and
# summary.executed count them (docs/notes/replanning.md, "Solver faults").
planner:
  solve_failure_rate: 0.1
