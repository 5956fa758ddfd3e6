"""TacTip marker detection, identity-keeping tracking and tap observations (see
docs/marker_tracker.md)."""
