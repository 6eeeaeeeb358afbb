# dVRK Master Tool Manipulator (MTMR) in AMBF's description format (ADF), written from the
# dVRK standard-DH table (FACTS.md). Each link's frame is its DH frame, so every joint turns
# about the parent's z axis through the parent's origin; the child pivot and axis are
# -Rx(alpha)^T (a, 0, d) and Rx(alpha)^T z, and `offset` is the DH offset.
# The parallelogram is real: a crank at the shoulder and a back link parallel to the upper arm
# close on the forearm's rear end (passive joints; `back_link-forearm` closes the loop).
# Masses follow the identified priors (FACTS.md); centres of mass are placed so the static
# gravity torques have the magnitudes measured on a real, counterbalanced MTMR.
# Extensions of ours: `max effort` (= ftmax), `armature`, `end effector`.
bodies:
- BODY top_panel
- BODY outer_yaw_link
- BODY upper_arm
- BODY forearm
- BODY wrist_platform_link
- BODY wrist_pitch_link
- BODY wrist_yaw_link
- BODY wrist_roll_link
- BODY crank
- BODY back_link
joints:
- JOINT outer_yaw
- JOINT shoulder_pitch
- JOINT elbow_pitch
- JOINT wrist_platform
- JOINT wrist_pitch
- JOINT wrist_yaw
- JOINT wrist_roll
- JOINT crank
- JOINT back_link
- JOINT back_link-forearm
namespace: /MTMR/
gravity: {x: 0.0, y: 0.0, z: -9.81}
ignore inter-collision: true
end effector: {body: wrist_roll_link, position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
BODY top_panel:
  name: top_panel
  mass: 0.0
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  location: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: box
  geometry: {x: 0.1, y: 0.1, z: 0.02}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.03}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY outer_yaw_link:
  name: outer_yaw_link
  mass: 1.5
  inertia: {ix: 0.01, iy: 0.01, iz: 0.01}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.04, height: 0.12, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY upper_arm:
  name: upper_arm
  mass: 10.98
  inertia: {ix: 0.05, iy: 0.06, iz: 0.06}
  inertial offset: {position: {x: -0.32339999999999997, y: 0.0018, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.02, height: 0.2794, axis: x}
  shape offset: {position: {x: -0.1397, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY forearm:
  name: forearm
  mass: 0.81
  inertia: {ix: 9.1125e-05, iy: 0.014609379375000002, iz: 0.014609379375000002}
  inertial offset: {position: {x: -0.34249999999999997, y: 0.0, z: -0.07}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.015, height: 0.4645, axis: x}
  shape offset: {position: {x: -0.23225, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY wrist_platform_link:
  name: wrist_platform_link
  mass: 0.21
  inertia: {ix: 0.0008, iy: 0.0008, iz: 0.0003}
  inertial offset: {position: {x: 0.0, y: 0.0, z: -0.05}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.01, height: 0.1, axis: y}
  shape offset: {position: {x: 0.0, y: 0.05, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY wrist_pitch_link:
  name: wrist_pitch_link
  mass: 0.066
  inertia: {ix: 4.0e-05, iy: 4.0e-05, iz: 2.0e-05}
  inertial offset: {position: {x: 0.019, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: sphere
  geometry: {radius: 0.006}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY wrist_yaw_link:
  name: wrist_yaw_link
  mass: 0.05
  inertia: {ix: 3.0e-05, iy: 3.0e-05, iz: 1.5e-05}
  inertial offset: {position: {x: 0.036, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: sphere
  geometry: {radius: 0.006}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY wrist_roll_link:
  name: wrist_roll_link
  mass: 0.02
  inertia: {ix: 1.0e-05, iy: 1.0e-05, iz: 5.0e-06}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: capsule
  geometry: {radius: 0.012, height: 0.06, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY crank:
  name: crank
  mass: 0.1
  inertia: {ix: 5.0e-06, iy: 8.583333333333336e-05, iz: 8.583333333333336e-05}
  inertial offset: {position: {x: 0.05, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.01, height: 0.1, axis: x}
  shape offset: {position: {x: 0.05, y: 0.0, z: 0.03}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY back_link:
  name: back_link
  mass: 1.0
  inertia: {ix: 5.0e-05, iy: 0.006530363333333331, iz: 0.006530363333333331}
  inertial offset: {position: {x: 0.18440399999999998, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.01, height: 0.2794, axis: x}
  shape offset: {position: {x: 0.1397, y: 0.0, z: 0.03}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
JOINT outer_yaw:
  name: outer_yaw
  parent: BODY top_panel
  child: BODY outer_yaw_link
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 1.0, z: 6.123233995736766e-17}
  type: revolute
  offset: -1.5707963267948966
  joint limits: {low: -1.13446, high: 0.69813}
  max effort: 1.861
  damping: 0.05
  armature: 0.01
  passive: false
JOINT shoulder_pitch:
  name: shoulder_pitch
  parent: BODY outer_yaw_link
  child: BODY upper_arm
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: -0.2794, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: -1.5707963267948966
  joint limits: {low: -0.31416, high: 1.13446}
  max effort: 3.217
  damping: 0.05
  armature: 0.01
  passive: false
JOINT elbow_pitch:
  name: elbow_pitch
  parent: BODY upper_arm
  child: BODY forearm
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: -0.3645, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: -1.0, z: 6.123233995736766e-17}
  type: revolute
  offset: 1.5707963267948966
  joint limits: {low: -0.87267, high: 0.61087}
  max effort: 1.96
  damping: 0.05
  armature: 0.01
  passive: false
JOINT wrist_platform:
  name: wrist_platform
  parent: BODY forearm
  child: BODY wrist_platform_link
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: -0.1506, z: -9.22159039757957e-18}
  child axis: {x: 0.0, y: 1.0, z: 6.123233995736766e-17}
  type: revolute
  offset: 0.0
  joint limits: {low: -1.658, high: 3.5779}
  max effort: 0.309
  damping: 0.005
  armature: 0.002
  passive: false
JOINT wrist_pitch:
  name: wrist_pitch
  parent: BODY wrist_platform_link
  child: BODY wrist_pitch_link
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: -1.0, z: 6.123233995736766e-17}
  type: revolute
  offset: 0.0
  joint limits: {low: -1.658, high: 3.2288}
  max effort: 0.0968
  damping: 0.002
  armature: 0.001
  passive: false
JOINT wrist_yaw:
  name: wrist_yaw
  parent: BODY wrist_pitch_link
  child: BODY wrist_yaw_link
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 1.0, z: 6.123233995736766e-17}
  type: revolute
  offset: -1.5707963267948966
  joint limits: {low: -0.7854, high: 0.7854}
  max effort: 0.0968
  damping: 0.002
  armature: 0.001
  passive: false
JOINT wrist_roll:
  name: wrist_roll
  parent: BODY wrist_yaw_link
  child: BODY wrist_roll_link
  parent pivot: {x: 0.0, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 1.5707963267948966
  joint limits: {low: -8.37758, high: 7.85398}
  max effort: 0.0229
  damping: 0.001
  armature: 0.0005
  passive: false
JOINT crank:
  name: crank
  parent: BODY upper_arm
  child: BODY crank
  parent pivot: {x: -0.2794, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: -1.5707963267948966
  damping: 0.0
  armature: 0.0
  passive: true
JOINT back_link:
  name: back_link
  parent: BODY crank
  child: BODY back_link
  parent pivot: {x: 0.1, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 1.5707963267948966
  damping: 0.0
  armature: 0.0
  passive: true
JOINT back_link-forearm:
  name: back_link-forearm
  parent: BODY back_link
  child: BODY forearm
  parent pivot: {x: 0.2794, y: 0.0, z: 0.0}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: -0.4645, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: -1.0, z: 0.0}
  type: revolute
  offset: 0.0
  damping: 0.0
  armature: 0.0
  passive: true
