"""The skills: each module holds the math as plain numpy functions/dataclasses and the thin LeafSystem wrapping it."""
