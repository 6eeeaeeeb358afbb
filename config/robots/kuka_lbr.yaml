# KUKA LBR iiwa 7 R800 in AMBF's description format (ADF), written from FACTS.md: link offsets
# 0.340 / 0.400 / 0.400 / 0.126 m along the chain (joint pivots at 0.15 + 0.19, 0.21 + 0.19,
# 0.21 + 0.19, 0.081 + 0.045 m), axes z, y, z, -y, z, y, z, all link frames aligned with the
# base at q = 0 (arm straight up, a singular pose); `home` bends the elbow with the flange
# pointing down. Limits and torques from the data sheet; masses and inertias are plausible
# values summing with the base to about 23.9 kg. `end effector` is the flange.
# Extensions of ours: `max effort`, `armature`, `end effector`.
bodies:
- BODY base
- BODY link1
- BODY link2
- BODY link3
- BODY link4
- BODY link5
- BODY link6
- BODY link7
joints:
- JOINT A1
- JOINT A2
- JOINT A3
- JOINT A4
- JOINT A5
- JOINT A6
- JOINT A7
namespace: /KUKA/
gravity: {x: 0.0, y: 0.0, z: -9.81}
ignore inter-collision: true
end effector: {body: link7, position: {x: 0.0, y: 0.0, z: 0.045}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
BODY base:
  name: base
  mass: 0.0
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.07}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  location: {position: {x: 0.0, y: 0.0, z: 0.0}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.07, height: 0.15, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.075}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link1:
  name: link1
  mass: 3.45
  inertia: {ix: 0.0218, iy: 0.0208, iz: 0.0077}
  inertial offset: {position: {x: 0.0, y: -0.03, z: 0.12}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.19, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.095}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link2:
  name: link2
  mass: 3.48
  inertia: {ix: 0.0208, iy: 0.0199, iz: 0.0072}
  inertial offset: {position: {x: 0.0, y: 0.04, z: 0.09}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.21, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.105}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link3:
  name: link3
  mass: 4.06
  inertia: {ix: 0.032, iy: 0.0304, iz: 0.0097}
  inertial offset: {position: {x: 0.0, y: 0.03, z: 0.13}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.19, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.095}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link4:
  name: link4
  mass: 3.48
  inertia: {ix: 0.0218, iy: 0.0207, iz: 0.0078}
  inertial offset: {position: {x: 0.0, y: -0.04, z: 0.08}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.21, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.105}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link5:
  name: link5
  mass: 2.16
  inertia: {ix: 0.0129, iy: 0.0111, iz: 0.0057}
  inertial offset: {position: {x: 0.0, y: 0.02, z: 0.11}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.19, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.095}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link6:
  name: link6
  mass: 2.35
  inertia: {ix: 0.0065, iy: 0.0063, iz: 0.0045}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.06}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.081, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0405}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
BODY link7:
  name: link7
  mass: 0.6
  inertia: {ix: 0.0012, iy: 0.0012, iz: 0.001}
  inertial offset: {position: {x: 0.0, y: 0.0, z: 0.02}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  shape: cylinder
  geometry: {radius: 0.06, height: 0.045, axis: z}
  shape offset: {position: {x: 0.0, y: 0.0, z: 0.0225}, orientation: {r: 0.0, p: 0.0, y: 0.0}}
  friction: {static: 0.5, rolling: 0.01}
  restitution: 0.0
JOINT A1:
  name: A1
  parent: BODY base
  child: BODY link1
  parent pivot: {x: 0.0, y: 0.0, z: 0.15}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.9670597283903604, high: 2.9670597283903604}
  max effort: 176.0
  damping: 0.1
  armature: 0.4
  passive: false
  home: 0.0
JOINT A2:
  name: A2
  parent: BODY link1
  child: BODY link2
  parent pivot: {x: 0.0, y: 0.0, z: 0.19}
  parent axis: {x: 0.0, y: 1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 1.0, z: 0.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.0943951023931953, high: 2.0943951023931953}
  max effort: 176.0
  damping: 0.1
  armature: 0.4
  passive: false
  home: 0.7
JOINT A3:
  name: A3
  parent: BODY link2
  child: BODY link3
  parent pivot: {x: 0.0, y: 0.0, z: 0.21}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.9670597283903604, high: 2.9670597283903604}
  max effort: 110.0
  damping: 0.1
  armature: 0.2
  passive: false
  home: 0.0
JOINT A4:
  name: A4
  parent: BODY link3
  child: BODY link4
  parent pivot: {x: 0.0, y: 0.0, z: 0.19}
  parent axis: {x: 0.0, y: -1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: -1.0, z: 0.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.0943951023931953, high: 2.0943951023931953}
  max effort: 110.0
  damping: 0.1
  armature: 0.2
  passive: false
  home: -1.4
JOINT A5:
  name: A5
  parent: BODY link4
  child: BODY link5
  parent pivot: {x: 0.0, y: 0.0, z: 0.21}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.9670597283903604, high: 2.9670597283903604}
  max effort: 110.0
  damping: 0.1
  armature: 0.1
  passive: false
  home: 0.0
JOINT A6:
  name: A6
  parent: BODY link5
  child: BODY link6
  parent pivot: {x: 0.0, y: 0.0, z: 0.19}
  parent axis: {x: 0.0, y: 1.0, z: 0.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 1.0, z: 0.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -2.0943951023931953, high: 2.0943951023931953}
  max effort: 40.0
  damping: 0.1
  armature: 0.05
  passive: false
  home: 1.04
JOINT A7:
  name: A7
  parent: BODY link6
  child: BODY link7
  parent pivot: {x: 0.0, y: 0.0, z: 0.081}
  parent axis: {x: 0.0, y: 0.0, z: 1.0}
  child pivot: {x: 0.0, y: 0.0, z: 0.0}
  child axis: {x: 0.0, y: 0.0, z: 1.0}
  type: revolute
  offset: 0.0
  joint limits: {low: -3.0543261909900767, high: 3.0543261909900767}
  max effort: 40.0
  damping: 0.1
  armature: 0.05
  passive: false
  home: 0.0
