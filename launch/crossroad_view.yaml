# The default pipeline (launch/crossroad.yaml) plus the live Foxglove view (the `view` extra:
# pip install -e '.[view]'). Open Foxglove -> Open connection -> ws://127.0.0.1:8765, then
# import the layout docs/foxglove/somv2v_layout.json.
#   somv2v launch launch/crossroad_view.yaml
#   somv2v launch launch/crossroad_view.yaml foxglove.port:=8766 foxglove.links:=[Car1-Car2]
# A bag instead of the simulator (e.g. from `somv2v bag import`): launch/bag_view.yaml.
master: auto
links: all
nodes:
  - node: lidar_sim
    params: {vtd: high, vehicles: links, loop: true}   # rate_hz: the scenario's (10 Hz here)
    respawn: true
  - node: scar
    params: {model: null, workers: 1}
    respawn: true
  - node: channel
    params: {vtd: high, workers: 2}
    respawn: true
  - node: monitor
    params: {period_s: 2.0}
  - node: foxglove
    params: {host: 127.0.0.1, port: 8765, scatterers: true, max_points: 30000}
    respawn: true
