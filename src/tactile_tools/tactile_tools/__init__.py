"""Tools for people watching the tactile graph (the Foxglove live view)."""
