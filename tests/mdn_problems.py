"""Small synthetic problems the model tests share."""

import numpy as np


def ambiguous_problem(n: int = 1200, seed: int = 0, inputs: int = 4):
    """y = +-(1 + 2 u) with a fair random sign the inputs cannot see: two modes per input."""
    rng = np.random.default_rng(seed)
    u = rng.random(n)
    sign = rng.choice([-1.0, 1.0], size=n)
    y = sign * (1.0 + 2.0 * u) + 0.05 * rng.standard_normal(n)
    x = np.column_stack([u * 10.0 + 3.0] + [rng.normal(size=n) for _ in range(inputs - 1)])
    return x.astype(np.float32), y
