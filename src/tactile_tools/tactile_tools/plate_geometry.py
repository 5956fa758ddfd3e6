"""The stimulus plate as the live view's 3D scene draws it, from the shared plate model."""

from __future__ import annotations

from tactile_common.plate import N_STIMULI, Plate, PlateError

from .live_view_core import PlateGeometry


def load_plate_geometry(path=None, tip_radius: float = 0.020) -> PlateGeometry:
    """PlateGeometry of a scene YAML file (None: the one installed with tactile_common).

    ValueError (PlateError) with the reason for a file that cannot be read or is invalid.
    """
    plate = Plate.load(path)
    if not tip_radius > 0:
        raise PlateError(f'tip radius must be > 0 m, got {tip_radius}')
    stimuli = range(1, N_STIMULI + 1)
    return PlateGeometry(
        crest_x=tuple(plate.crest_x(k) for k in stimuli),
        radii=tuple(plate.radii),
        lroc=tuple(plate.lroc(k) for k in stimuli),
        half_width=plate.stimulus_half_width,
        ridge_length=plate.ridge_length,
        plate_top_z=plate.plate_top_z,
        crest_z=plate.surface_z,
        tip_radius=tip_radius,
    )
