# The default pipeline: simulated LiDAR of the six link vehicles (high VTD world) at 10 Hz
# -> ScaR on the shipped ONNX model (two feature threads, each taking its share of the pairs through
# features and one batched inference; pinned one to each CPU on a 2-core machine) -> channel
# model, for the 18 links of the crossroad; `monitor` prints a live per-link summary.
# The links are listed once (`links: all`); `workers: N` shares a node's links among N processes
# (runtime/sharding.py): two channel processes, so that both cores work on a frame at once.
#   somv2v launch launch/crossroad.yaml                       # as is
#   somv2v launch launch/crossroad.yaml scar.model:=my.onnx   # another model
#   somv2v launch launch/crossroad.yaml channel.workers:=1 scar.workers:=2
#   somv2v launch launch/crossroad.yaml lidar_sim.rate_hz:=5
#   somv2v launch launch/crossroad.yaml --check               # print the processes it would start
# respawn_delay 0.2: a killed node is back (and every link at 10 Hz) within about 2 s (docs/streaming.md, faults)
master: auto
links: all
nodes:
  - node: lidar_sim
    params: {vtd: high, vehicles: links, loop: true}   # rate_hz: the scenario's (10 Hz here)
    respawn: true
    respawn_delay: 0.2
  - node: scar
    params: {model: null, workers: 1}
    respawn: true
    respawn_delay: 0.2
  - node: channel
    params: {vtd: high, workers: 2}
    respawn: true
    respawn_delay: 0.2
  - node: monitor
    params: {period_s: 2.0}
