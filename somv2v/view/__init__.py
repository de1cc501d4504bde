"""somv2v in Foxglove's well-known schemas (the `view` extra: foxglove-sdk). No transport here.

scene.py builds the messages from somv2v's (LidarScan, ScattererMap, ChannelState);
publisher.py logs them to foxglove-sdk channels of a context: the live `foxglove` node
serves that context over a WebSocket, `somv2v bag export --foxglove` writes it to MCAP.
"""
