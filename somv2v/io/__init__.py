"""Logged LiDAR in and standard views out, without any transport.

Readers (one module per format) turn a log into per-vehicle sequences of `SensorFrame`
(stamp, points in the sensor frame, 4x4 sensor pose in the world, optional velocity);
`timeline` puts them on the 10 Hz frame clock with common stamps; `scans` makes the
level, yaw-only LidarScan fields somv2v's wire contract holds. The libraries of the
formats (rosbags, pypcd4, plyfile, velodyne-decoder) are the `io` extra and are imported
only by the reader that needs them.
"""
