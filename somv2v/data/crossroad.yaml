# The urban crossroad of Han et al. (Sec. II, Table I), as somv2v builds it.
#
# World frame: x east, y north, z up, metres, origin at the centre of the crossroad.
# The horizontal street runs along x, the vertical street along y; both are 20 m wide with
# two lanes each way (right-hand traffic: eastbound on y < 0, northbound on x > 0).
# The paper gives velocities (m/snapshot) and movement windows but no start positions:
# the `start` positions below are ours, chosen so that no two vehicles in a lane collide
# and the 18 links span 5 m to ~150 m.
name: urban_crossroad
snapshots: 1500          # per VTD
rate_hz: 10              # one snapshot = one LiDAR sweep = 100 ms
frequency_hz: 28.0e+9
bandwidth_hz: 2.0e+9

ground:
  size: [320.0, 320.0]   # square, centred on the origin (or on `centre: [x, y]`, optional)
  material: asphalt_concrete   # ITU ground materials are undefined at 28 GHz

# Radio materials: Sionna RT ITU-R P.2040 names. scattering: the diffuse-scattering
# coefficient S in [0, 1] (Sionna's Lambertian model). Values follow the usual ranges for
# mmWave urban ray tracing (rough facades scatter more than glass or car bodies).
materials:
  asphalt_concrete: {scattering: 0.2}
  concrete: {scattering: 0.4}
  brick: {scattering: 0.5}
  glass: {scattering: 0.1}
  wood: {scattering: 0.6}
  metal: {scattering: 0.2}

# Buildings: footprint [xmin, ymin, xmax, ymax] and height (m).
buildings:
  - {name: ne1, footprint: [14, 14, 44, 40], height: 24, material: concrete}
  - {name: ne2, footprint: [50, 14, 80, 36], height: 15, material: glass}
  - {name: ne3, footprint: [86, 14, 140, 40], height: 30, material: concrete}
  - {name: ne4, footprint: [14, 46, 40, 90], height: 18, material: brick}
  - {name: ne5, footprint: [14, 96, 42, 140], height: 36, material: glass}
  - {name: nw1, footprint: [-46, 14, -14, 38], height: 20, material: brick}
  - {name: nw2, footprint: [-84, 14, -52, 42], height: 32, material: glass}
  - {name: nw3, footprint: [-140, 14, -90, 34], height: 12, material: concrete}
  - {name: nw4, footprint: [-40, 44, -14, 100], height: 26, material: concrete}
  - {name: nw5, footprint: [-42, 106, -14, 140], height: 14, material: brick}
  - {name: sw1, footprint: [-40, -40, -14, -14], height: 16, material: glass}
  - {name: sw2, footprint: [-90, -36, -46, -14], height: 28, material: concrete}
  - {name: sw3, footprint: [-140, -44, -96, -14], height: 20, material: brick}
  - {name: sw4, footprint: [-38, -92, -14, -46], height: 34, material: concrete}
  - {name: sw5, footprint: [-44, -140, -14, -98], height: 10, material: brick}
  - {name: se1, footprint: [14, -44, 48, -14], height: 22, material: concrete}
  - {name: se2, footprint: [54, -38, 92, -14], height: 12, material: brick}
  - {name: se3, footprint: [98, -40, 140, -14], height: 26, material: glass}
  - {name: se4, footprint: [14, -96, 36, -50], height: 18, material: glass}
  - {name: se5, footprint: [14, -140, 44, -102], height: 30, material: concrete}

# Trees on the four sidewalks: rows at |offset| from the street axis, every `spacing` m,
# from `from` to `to` m away from the crossroad centre, on both arms of both streets.
# A tree is a trunk (box) and a crown (icosphere).
trees:
  material: wood
  offset: 12.0
  spacing: 16.0
  from: 20.0
  to: 140.0
  trunk: {width: 0.4, height: 3.0}
  crown: {radius: 2.0, centre_height: 4.8}

# Vehicle types: size [length, width, height] (m); LiDAR + antenna mount in the vehicle
# frame (REP 103: x forward, y left, z up, origin at the footprint centre on the ground).
# Cars are 1.45 m high so that their LiDAR height stays below h_th = 1.5 m (dynamic class).
vehicle_types:
  car: {size: [4.5, 1.8, 1.45], mount: [0.0, 0.0, 1.75], material: metal}
  van: {size: [5.5, 2.0, 2.2], mount: [0.0, 0.0, 2.5], material: metal}
  bus: {size: [12.0, 2.5, 3.2], mount: [0.0, 0.0, 3.5], material: metal}
  truck: {size: [8.0, 2.5, 3.0], mount: [0.0, 0.0, 3.3], material: metal}

# Table I: velocity in m/snapshot, movement from `move: [start, end]` snapshot. A vehicle
# moves between those snapshots and stands still before and after. `start`: position of its
# footprint centre at snapshot 1 (ours). Heading (yaw) follows the velocity.
vehicles:
  Car1: {type: car, start: [-60.0, -2.0], velocity: [0.0833, 0, 0], move: [1, 300]}
  Car2: {type: car, start: [50.0, 2.0], velocity: [-0.1, 0, 0], move: [1, 830]}
  Car3: {type: car, start: [25.0, 6.0], velocity: [-0.1, 0, 0], move: [1, 950]}
  Car4: {type: car, start: [2.0, -60.0], velocity: [0, 0.07, 0], move: [1, 1500]}
  Car5: {type: car, start: [-2.0, 70.0], velocity: [0, -0.15, 0], move: [1, 835]}
  Car6: {type: car, start: [6.0, -40.0], velocity: [0, 0.06, 0], move: [1, 1500]}
  S1: {type: car, start: [2.0, -100.0], velocity: [0, 0.04, 0], move: [1, 1500]}
  S2: {type: van, start: [6.0, -90.0], velocity: [0, 0.03, 0], move: [1, 1500]}
  S3: {type: bus, start: [-6.0, 60.0], velocity: [0, -0.05, 0], move: [1, 1500]}
  S4: {type: car, start: [6.0, 55.0], velocity: [0, 0.05, 0], move: [1, 1500]}
  S5: {type: car, start: [-30.0, -6.0], velocity: [0.05, 0, 0], move: [1, 320]}
  S6: {type: truck, start: [-6.0, 110.0], velocity: [0, -0.1, 0], move: [1, 480]}
  S7: {type: car, start: [2.0, 30.0], velocity: [0, 0.03, 0], move: [1, 1500]}
  S8: {type: van, start: [-6.0, -20.0], velocity: [0, -0.03, 0], move: [1, 1500]}
  S9: {type: car, start: [90.0, 6.0], velocity: [-0.01, 0, 0], move: [1, 1500]}
  S10: {type: car, start: [-95.0, -2.0], velocity: [0.01, 0, 0], move: [1, 1500]}
  S11: {type: van, start: [-112.0, -6.0], velocity: [0.06, 0, 0], move: [1, 1500]}
  S12: {type: car, start: [2.0, -130.0], velocity: [0, 0.02, 0], move: [1, 1500]}
  S13: {type: car, start: [-2.0, 130.0], velocity: [0, -0.03, 0], move: [1, 1500]}
  S14: {type: car, start: [120.0, 2.0], velocity: [-0.02, 0, 0], move: [1, 1500]}

# Vehicular traffic densities: which vehicles exist. Car1-Car6 are in all three.
vtd:
  high: [Car1, Car2, Car3, Car4, Car5, Car6, S1, S2, S3, S4, S5, S6, S7, S8, S9, S10, S11, S12, S13, S14]
  medium: [Car1, Car2, Car3, Car4, Car5, Car6, S1, S3, S5, S7, S9, S11]
  low: [Car1, Car2, Car3, Car4, Car5, Car6]

# The 18 directed links among Car1-Car6 (Tx -> Rx): 6 on the horizontal street,
# 6 on the vertical street, 6 across the two.
links:
  - {tx: Car1, rx: Car2, street: horizontal}
  - {tx: Car2, rx: Car1, street: horizontal}
  - {tx: Car1, rx: Car3, street: horizontal}
  - {tx: Car3, rx: Car1, street: horizontal}
  - {tx: Car2, rx: Car3, street: horizontal}
  - {tx: Car3, rx: Car2, street: horizontal}
  - {tx: Car4, rx: Car5, street: vertical}
  - {tx: Car5, rx: Car4, street: vertical}
  - {tx: Car4, rx: Car6, street: vertical}
  - {tx: Car6, rx: Car4, street: vertical}
  - {tx: Car5, rx: Car6, street: vertical}
  - {tx: Car6, rx: Car5, street: vertical}
  - {tx: Car1, rx: Car4, street: across}
  - {tx: Car4, rx: Car1, street: across}
  - {tx: Car2, rx: Car5, street: across}
  - {tx: Car5, rx: Car2, street: across}
  - {tx: Car3, rx: Car6, street: across}
  - {tx: Car6, rx: Car3, street: across}
