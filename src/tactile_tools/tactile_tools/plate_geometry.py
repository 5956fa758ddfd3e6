"""The stimulus plate as the live view's 3D scene draws it, from the shared scene file."""

from __future__ import annotations

from sim_tactip.scene import N_STIMULI, SceneConfig, SceneError

from .live_view_core import PlateGeometry


def load_plate_geometry(path=None) -> PlateGeometry:
    """PlateGeometry of a scene YAML file (None: the workspace's sim_scene.yaml).

    ValueError with the reason for a file that cannot be read or is invalid.
    """
    try:
        config = SceneConfig.load(path)
    except SceneError as error:
        raise ValueError(str(error)) from error
    stimuli = range(1, N_STIMULI + 1)
    return PlateGeometry(
        crest_x=tuple(config.crest_x(k) for k in stimuli),
        radii=tuple(config.radii),
        lroc=tuple(config.lroc(k) for k in stimuli),
        half_width=config.stimulus_half_width,
        ridge_length=config.ridge_length,
        plate_top_z=config.plate_top_z,
        crest_z=config.surface_z,
        tip_radius=config.tip_radius,
    )
