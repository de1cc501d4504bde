# Your own LiDAR, live: a somv2v bag (from `somv2v bag import`) replayed in a loop into ScaR and
# the channel model, shown in Foxglove (ws://127.0.0.1:8765; layout docs/foxglove/somv2v_layout.json).
# The vehicles must carry the scenario's names (Car1 ... Car6: --map /car1/points=Car1,...) and
# `links` names the links among them:
#   somv2v launch launch/bag_view.yaml replay.bag:=bags/mine.mcap links:=[Car1-Car2,Car2-Car1]
# The links and vehicle names are the shipped crossroad's unless a scenario of your own names them:
#   somv2v launch launch/bag_view.yaml replay.bag:=bags/mine.mcap scenario:=my_world.yaml
# (scar says once when a link vehicle sends no scan, e.g. a name that differs from the bag's.)
master: auto
nodes:
  - node: replay
    params: {bag: bags/mine.mcap, rate: 1.0, loop: true}
  - node: scar
    params: {links: all, model: null}
    respawn: true
  - node: channel
    params: {vtd: high, links: all}
    respawn: true
  - node: foxglove
    params: {host: 127.0.0.1, port: 8765, links: all, scatterers: true, max_points: 30000}
    respawn: true
  - node: monitor
    params: {links: all, period_s: 2.0}
