# dVRK Patient Side Manipulator (PSM1) in AMBF's description format (ADF), written from the
# dVRK's public modified-DH table of the PSM (outer_yaw, outer_pitch, outer_insertion, outer_roll,
# outer_wrist_pitch, outer_wrist_yaw) and a jaw. Each link's frame is its modified-DH frame:
# joint i turns (or slides) about Rx(alpha) z through (a, 0, 0) of the parent frame, the child
# pivot is (0, 0, -d) and its axis z; `offset` is the DH theta offset. The base frame is the
# remote centre of motion (RCM): the yaw and pitch axes meet there and the insertion axis passes
# through it, so the parallelogram of the real arm is kinematically implied, not modelled.
# Masses are plausible guesses (the real arm is heavier and counterbalanced); the wrist
# motors' reflected inertia is the joints' `armature`. Extensions of ours: `max effort`,
# `armature`, `home` (insertion 0.12 m: the tool tip past the RCM), `end effector`.
bodies:
- BODY base_link
- BODY yaw_link
- BODY pitch_link
- BODY insertion_link
- BODY tool_roll_link
- BODY wrist_pitch_link
- BODY wrist_yaw_link
- BODY jaw_link
joints:
- JOINT outer_yaw
- JOINT outer_pitch
- JOINT outer_insertion
- JOINT outer_roll
- JOINT outer_wrist_pitch
- JOINT outer_wrist_yaw
- JOINT jaw
namespace: /PSM1/
gravity: {x: 0.0, y: 0.0, z: -9.81}
ignore inter-collision: true
end effector: {body: wrist_yaw_link, position: {x: 0.0102, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
BODY base_link:
  name: base_link
  mass: 0.0
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  location: {position: {x: 0.0, y: 0.0, z: 0.5}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.06, y: 0.06, z: 0.02}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.5}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY yaw_link:
  name: yaw_link
  mass: 2.0
  inertia: {ix: 0.02, iy: 0.02, iz: 0.004}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.15}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.03, height: 0.3, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.15}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY pitch_link:
  name: pitch_link
  mass: 3.0
  inertia: {ix: 0.004, iy: 0.03, iz: 0.03}
  inertial offset: {position: {x: -0.08, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.03, height: 0.3, axis: x}
  shape offset: {position: {x: -0.15, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY insertion_link:
  name: insertion_link
  mass: 1.0
  inertia: {ix: 0.003, iy: 0.003, iz: 0.001}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.05}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.05, y: 0.05, z: 0.1}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.05}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY tool_roll_link:
  name: tool_roll_link
  mass: 0.3
  inertia: {ix: 0.004, iy: 0.004, iz: 2e-05}
  inertial offset: {position: {x: 0.0, y: 0.0, z: -0.2}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.0042, height: 0.4, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: -0.2}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY wrist_pitch_link:
  name: wrist_pitch_link
  mass: 0.02
  inertia: {ix: 1e-06, iy: 1e-06, iz: 1e-06}
  inertial offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.01, y: 0.008, z: 0.008}
  shape offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY wrist_yaw_link:
  name: wrist_yaw_link
  mass: 0.01
  inertia: {ix: 5e-07, iy: 5e-07, iz: 5e-07}
  inertial offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.01, y: 0.006, z: 0.004}
  shape offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
BODY jaw_link:
  name: jaw_link
  mass: 0.005
  inertia: {ix: 2e-07, iy: 2e-07, iz: 2e-07}
  inertial offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.01, y: 0.002, z: 0.004}
  shape offset: {position: {x: 0.005, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  damping: {linear: 0.0, angular: 0.0}
JOINT outer_yaw:
  name: outer_yaw
  parent: BODY base_link
  child: BODY yaw_link
  type: revolute
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: -1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: 1.5707963267948966
  joint limits: {low: -1.5708, high: 1.5708}
  max effort: 8.0
  armature: 0.02
  damping: 0.2
  home: 0.0
  passive: false
JOINT outer_pitch:
  name: outer_pitch
  parent: BODY yaw_link
  child: BODY pitch_link
  type: revolute
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: -1.5707963267948966
  joint limits: {low: -0.7854, high: 0.7854}
  max effort: 8.0
  armature: 0.02
  damping: 0.2
  home: 0.0
  passive: false
JOINT outer_insertion:
  name: outer_insertion
  parent: BODY pitch_link
  child: BODY insertion_link
  type: prismatic
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: -1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.4318}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: 0.0
  joint limits: {low: 0.0, high: 0.24}
  max effort: 30.0
  armature: 0.2
  damping: 1.0
  home: 0.12
  passive: false
JOINT outer_roll:
  name: outer_roll
  parent: BODY insertion_link
  child: BODY tool_roll_link
  type: revolute
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: -0.4162}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: 0.0
  joint limits: {low: -3.0, high: 3.0}
  max effort: 0.5
  armature: 0.0005
  damping: 0.005
  home: 0.0
  passive: false
JOINT outer_wrist_pitch:
  name: outer_wrist_pitch
  parent: BODY tool_roll_link
  child: BODY wrist_pitch_link
  type: revolute
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: -1.5707963267948966
  joint limits: {low: -1.3963, high: 1.3963}
  max effort: 0.5
  armature: 0.0002
  damping: 0.002
  home: 0.0
  passive: false
JOINT outer_wrist_yaw:
  name: outer_wrist_yaw
  parent: BODY wrist_pitch_link
  child: BODY wrist_yaw_link
  type: revolute
  parent pivot: {x: 0.0091, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: -1.5707963267948966
  joint limits: {low: -1.3963, high: 1.3963}
  max effort: 0.5
  armature: 0.0002
  damping: 0.002
  home: 0.0
  passive: false
JOINT jaw:
  name: jaw
  parent: BODY wrist_yaw_link
  child: BODY jaw_link
  type: revolute
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  offset: 0.0
  joint limits: {low: 0.0, high: 1.0472}
  max effort: 0.5
  armature: 0.0001
  damping: 0.001
  home: 0.3
  passive: false
