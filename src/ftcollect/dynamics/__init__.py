"""The model-based estimator: the arm's rigid-body dynamics linear in its parameters
(`model.py`), joint friction (`friction.py`), identification from a release
(`identify.py`), the generalized momentum observer and the inverse-dynamics estimate
(`observer.py`), and the run directory they share with the networks (`run.py`)."""
