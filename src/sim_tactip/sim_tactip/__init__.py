"""PyBullet TacTip simulation: scene, soft-tip model, renderer, sim camera, data sets."""
