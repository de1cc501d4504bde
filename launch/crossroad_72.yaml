# 72 links: the crossroad with nine link vehicles of the high VTD (Car1-Car6, S5, S7, S8) and all
# 9 x 8 directed pairs among them (somv2v/data/crossroad_72.yaml, `scenario: crossroad_72`, written by
# benchmarks/scenario_72.py). Same graph as launch/crossroad.yaml; the links are shared among the
# workers by one parameter each (runtime/sharding.py).
#   somv2v launch launch/crossroad_72.yaml
#   somv2v launch launch/crossroad_72.yaml scar.workers:=1 channel.workers:=3
#   somv2v bench --links 72       # the latency and CPU of this graph on a replayed bag
# pin_threads false: here the simulator's sweeps of nine vehicles share the cores with the frame, and
# four feature threads pinned to two CPUs could not move away from it (fifteenth session, this
# launch: p99 124 ms pinned against 94 unpinned; on a replayed bag pinned is the faster, 75 against 131;
# docs/streaming.md)
master: auto
links: all
nodes:
  - node: lidar_sim
    params: {scenario: crossroad_72, vtd: high, vehicles: links, loop: true}   # rate_hz: the scenario's
    respawn: true
    respawn_delay: 0.2
  - node: scar
    params: {scenario: crossroad_72, model: null, workers: 2, pin_threads: false}
    respawn: true
    respawn_delay: 0.2
  - node: channel
    params: {scenario: crossroad_72, vtd: high, workers: 2}
    respawn: true
    respawn_delay: 0.2
  - node: monitor
    params: {scenario: crossroad_72, period_s: 2.0}
