"""On-demand timing and accuracy comparisons against peers in the same run (never part of the test suite)."""
