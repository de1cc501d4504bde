"""Node types that `somv2v run` and launch files can start: name -> "module:main".

A node's main(params: dict, remaps: dict, name: str, should_stop: () -> bool) runs until
should_stop() is true. Modules are imported only when that node starts.
"""
NODE_TYPES = {
    "master": "runtime.master:main",
    "lidar_sim": "nodes.lidar_sim:main",
    "replay": "nodes.replay:main",
    "scar": "nodes.scar:main",
    "channel": "nodes.channel:main",
    "recorder": "nodes.recorder:main",
    "monitor": "nodes.monitor:main",
    "foxglove": "nodes.foxglove:main",
    # test and benchmark helpers
    "synthetic_lidar": "nodes.synthetic:lidar_main",
}
