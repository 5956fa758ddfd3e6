"""Perception under perceptual aliasing: MDN, NN and sparse-GP models, training, Bayesian
optimisation, the paper's experiment and the predictor node (see docs/mdn_perception.md)."""
