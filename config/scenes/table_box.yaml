# A table on the MTM's -x side at handle height and a 0.5 kg box on it, 18 mm from the handle:
# the line of the obstacle scenario runs into it. Frames: the MTMR base (= world) frame.
objects:
  - name: table
    type: box
    size: [0.30, 0.20, 0.02]       # [m] full extents
    mass: 0.0                      # static
    position: [-0.18, -0.3645, -0.159]
    friction: 0.5
  - name: box
    type: box
    size: [0.04, 0.04, 0.04]
    mass: 0.5                      # [kg]: slides at 0.5 * 0.5 * 9.81 = 2.45 N
    position: [-0.05, -0.3645, -0.1289]
    friction: 0.5
