"""Runnable experiments: ``python -m scenarios.NAME``; ``python -m scenarios`` lists them."""
import matplotlib

matplotlib.use("Agg")  # scenarios write PNGs; there is no display here
