"""Perception under perceptual aliasing: MDN, NN and sparse-GP models, training, Bayesian
optimisation, the paper's experiment, the predictor node and the decision node
(see docs/mdn_perception.md)."""
