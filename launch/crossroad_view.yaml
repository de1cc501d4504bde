# The default pipeline (launch/crossroad.yaml) plus the live Foxglove view (the `view` extra:
# pip install -e '.[view]'). Open Foxglove -> Open connection -> ws://127.0.0.1:8765, then
# import the layout docs/foxglove/somv2v_layout.json.
#   somv2v launch launch/crossroad_view.yaml
#   somv2v launch launch/crossroad_view.yaml foxglove.port:=8766 foxglove.links:=[Car1-Car2]
# A bag instead of the simulator (e.g. from `somv2v bag import`): launch/bag_view.yaml.
master: auto
nodes:
  - node: lidar_sim
    params: {vtd: high, vehicles: links, rate_hz: 10, loop: true}
    respawn: true
  - node: scar
    params: {links: all, model: null}
    respawn: true
  - node: channel
    name: channel_a
    params: {vtd: high, links: [Car1-Car2, Car2-Car1, Car1-Car3, Car3-Car1, Car2-Car3, Car3-Car2, Car4-Car5, Car5-Car4, Car4-Car6]}
    respawn: true
  - node: channel
    name: channel_b
    params: {vtd: high, links: [Car6-Car4, Car5-Car6, Car6-Car5, Car1-Car4, Car4-Car1, Car2-Car5, Car5-Car2, Car3-Car6, Car6-Car3]}
    respawn: true
  - node: monitor
    params: {links: all, period_s: 2.0}
  - node: foxglove
    params: {host: 127.0.0.1, port: 8765, links: all, scatterers: true, max_points: 30000}
    respawn: true
