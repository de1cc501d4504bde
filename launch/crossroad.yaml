# The default pipeline: simulated LiDAR of the six link vehicles (high VTD world) at 10 Hz
# -> ScaR on the shipped ONNX model (one batched inference per frame) -> channel model,
# for the 18 links of the crossroad. The channel model runs in two processes (9 links
# each) so that both cores work on a frame at once; `monitor` prints a live per-link summary.
#   somv2v launch launch/crossroad.yaml                       # as is
#   somv2v launch launch/crossroad.yaml scar.model:=my.onnx   # another model
#   somv2v launch launch/crossroad.yaml lidar_sim.rate_hz:=5
# respawn_delay 0.2: a killed node is back (and every link at 10 Hz) within about 2 s (docs/streaming.md, faults)
master: auto
nodes:
  - node: lidar_sim
    params: {vtd: high, vehicles: links, rate_hz: 10, loop: true}
    respawn: true
    respawn_delay: 0.2
  - node: scar
    params: {links: all, model: null}
    respawn: true
    respawn_delay: 0.2
  - node: channel
    name: channel_a
    params: {vtd: high, links: [Car1-Car2, Car2-Car1, Car1-Car3, Car3-Car1, Car2-Car3, Car3-Car2, Car4-Car5, Car5-Car4, Car4-Car6]}
    respawn: true
    respawn_delay: 0.2
  - node: channel
    name: channel_b
    params: {vtd: high, links: [Car6-Car4, Car5-Car6, Car6-Car5, Car1-Car4, Car4-Car1, Car2-Car5, Car5-Car2, Car3-Car6, Car6-Car3]}
    respawn: true
    respawn_delay: 0.2
  - node: monitor
    params: {links: all, period_s: 2.0}
