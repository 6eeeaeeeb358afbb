# A static block 10 mm under the PSM1 tip at home (the tool pointing down, -z): the teleop
# scenario drives the tool into it. Positions in the world frame, where the PSM's base (its
# remote centre of motion) sits at z = 0.5 m: the block's top is at base z = -0.1235 m.
objects:
  - name: block
    type: box
    size: [0.06, 0.06, 0.04]       # [m] full extents
    mass: 0.0                      # static
    position: [-0.0102, 0.0, 0.3565]
    friction: 0.5
