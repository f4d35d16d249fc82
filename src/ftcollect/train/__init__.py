"""Training, evaluation and export of the wrench estimators (needs the `train` extra: torch)."""
