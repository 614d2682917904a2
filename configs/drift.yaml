# The mine drift: the single definition used by soil_mpm, vehicle and the cameras.
# Frame: z up, x along the drift towards the face at x = length, y lateral (0 = centre line).
width: 9.0          # m [paper]
height: 4.5         # m, crown of the rounded roof [paper]
wall_height: 3.0    # m, springing line of the roof arc [our choice; paper gives only 4.5 m total]
length: 30.0        # m, modelled length (vehicle starts near x = 0..10)
pile_depth: 9.0     # m, the muck pile fills x in [length - pile_depth, length]
floor_friction: 0.8 # Coulomb coefficient [approx]
wall_friction: 0.6  # Coulomb coefficient [approx]
