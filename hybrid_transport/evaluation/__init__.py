"""Evaluation: play controllers on a scenario's episodes, count outcomes, plot and record them."""
