# The stimulus plate and the simulated tip, installed with tactile_common
# (share/tactile_common/config/). The scene section is the plate
# (tactile_common.plate: tap CLI, recording converters, decision node, and the
# rig's plate, laid out the same way); the sensor section is the simulated tip
# (sim_tactip). Pass another file with --scene or the scene_file parameter.
# Work frame 'work': origin at the centre of
# the stimulus plate's top surface, x across the ridges, y along them, z up.
# Lengths in metres, angles in radians (CLIs and plots show mm/deg/LROC).
scene:
  plate_top_z: 0.0            # plate top surface
  surface_z: 0.010            # crest height of every stimulus (bridge parameter surface_z)
  stimulus_spacing: 0.070     # stimulus k crest at x = (k - 5) * spacing
  stimulus_half_width: 0.030  # each stimulus block spans crest_x +/- this in x (10 mm gaps)
  ridge_length: 0.200         # along y, centred on y = 0: the tip never reaches the ends
  flank_angle: 1.0472         # flank slope (60 deg) where a ridge's arc meets straight sides
  # Radius of curvature of stimuli 1..9 (m). 1 is a sharp edge (0.05 mm print
  # radius) and 9 is flat (0 = flat): their LROC labels keep the equal spacing.
  radii: [0.00005, 0.00125, 0.0025, 0.005, 0.010, 0.020, 0.040, 0.080, 0.0]
sensor:
  tip_radius: 0.020           # outer radius of the hemispherical tip
  marker_pitch: 0.003         # hexagonal pitch on the skin (arc length)
  marker_rings: 6             # centre + 6 rings = 127 markers
  # Default pose with no controller: 20 mm above stimulus 5's crest.
  initial_pose: {x: 0.0, y: 0.0, z: 0.030, theta: 0.0}
